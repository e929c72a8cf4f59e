"""Example inputs for `popout deform-image` from a held-out render: the view as an RGBA picture,
and a handles and a targets file that raise one arm of the figure while its head and feet stay.

`make demo` uses it to end by deforming an image nobody picked by hand:

    python -m pipelines.image.examples --render DATA/render --out DIR [--split test]
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from pipelines.data.index import open_shard
from pipelines.image.image_io import write_png
from pipelines.reconstruction.data import decode_png, index_views

# Handles sit this many pixels inside the silhouette, so that each lies on the reconstruction.
INSET = 2
# The raised handle moves up by this share of the object's height.
RAISE = 0.2


@dataclass(frozen=True)
class ExampleInputs:
    """The files `popout deform-image` takes, and the view they come from."""

    image: Path
    handles: Path
    targets: Path
    sample_id: str


def view_picture(render_dir: Path, split: str = "test") -> tuple[str, np.ndarray]:
    """The first orthographic view of `split` as (sample id, RGBA image)."""
    index = index_views(render_dir, split)
    if not index.groups:
        raise ValueError(f"no orthographic {split} views in {render_dir}; render with "
                         "--projection orthographic (or mixed) and a non-empty split")
    group = index.groups[0]
    row = open_shard(group.path).read_row_group(
        group.index, columns=["sample_id", "image_png", "mask_png"]).to_pylist()[group.rows[0]]
    rgb = decode_png(row["image_png"])[..., :3]
    mask = decode_png(row["mask_png"])
    alpha = mask if mask.ndim == 2 else mask[..., 0]
    return row["sample_id"], np.dstack([rgb, alpha]).astype(np.uint8)


def arm_raise(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Handle pixels (head, both extremes of the width, both feet) and their targets: the
    width extreme farther from the object's centre (an outstretched arm, in most views) moves
    up by RAISE of the object's height, the others stay."""
    kernel = np.ones((2 * INSET + 1, 2 * INSET + 1), np.uint8)
    inner = cv2.erode(mask.astype(np.uint8), kernel) > 0
    if inner.sum() < 5:
        raise ValueError("the object is too small for example handles")
    rows, cols = np.nonzero(inner)
    height = rows.max() - rows.min()
    feet = rows >= rows.max() - 0.1 * height
    picks = [np.argmin(rows), np.argmin(cols), np.argmax(cols),
             np.flatnonzero(feet)[np.argmin(cols[feet])],
             np.flatnonzero(feet)[np.argmax(cols[feet])]]
    handles = np.unique(np.column_stack([cols[picks], rows[picks]]), axis=0)
    targets = handles.astype(float)
    sides = [np.argmin(handles[:, 0]), np.argmax(handles[:, 0])]
    raised = max(sides, key=lambda i: abs(handles[i, 0] - cols.mean()))
    targets[raised, 1] -= RAISE * height
    return handles, targets


def write_example(render_dir: Path, out: Path, split: str = "test") -> ExampleInputs:
    """Write input.png, handles.txt and targets.txt for the first view of `split` into `out`."""
    sample_id, picture = view_picture(render_dir, split)
    handles, targets = arm_raise(picture[..., 3] > 127)
    out.mkdir(parents=True, exist_ok=True)
    inputs = ExampleInputs(out / "input.png", out / "handles.txt", out / "targets.txt",
                           sample_id)
    write_png(inputs.image, picture)
    np.savetxt(inputs.handles, handles, fmt="%d")
    np.savetxt(inputs.targets, targets, fmt="%.1f")
    return inputs


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m pipelines.image.examples",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--render", type=Path, required=True, help="DATA/render folder")
    parser.add_argument("--out", type=Path, required=True, help="folder for the three files")
    parser.add_argument("--split", default="test", help="split to take the view from")
    args = parser.parse_args(argv)
    try:
        inputs = write_example(args.render, args.out, args.split)
    except (FileNotFoundError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{inputs.sample_id}: {inputs.image}, {inputs.handles}, {inputs.targets}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
