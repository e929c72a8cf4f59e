"""A contact sheet of rendered views (`datagen preview`): one row per view with its RGB image,
coverage mask, depth and normals side by side, so a person sees at a glance that they agree."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
from PIL import Image, ImageDraw

import schemas
from datagen.jobs.manifest import committed_shards

PANELS = ("rgb", "mask", "depth", "normals")
COLUMNS = ("mesh_id", "view", "renderer", "projection", "width", "height", "image_png",
           "mask_png", "depth", "normals_png")
LABEL_HEIGHT = 14


def _decode(png: bytes) -> Image.Image:
    return Image.open(io.BytesIO(png)).convert("RGB")


def depth_picture(depth: np.ndarray) -> Image.Image:
    """Depth coloured near = bright yellow to far = dark blue (viridis), background black."""
    from matplotlib import colormaps

    hit = depth > 0
    picture = np.zeros((*depth.shape, 3), dtype=np.uint8)
    if hit.any():
        near, far = depth[hit].min(), depth[hit].max()
        scaled = 1.0 - (depth[hit] - near) / max(far - near, 1e-9)
        picture[hit] = (colormaps["viridis"](scaled)[:, :3] * 255).astype(np.uint8)
    return Image.fromarray(picture)


def _panels(row: dict) -> list[Image.Image]:
    depth = np.asarray(row["depth"], dtype=np.float32).reshape(row["height"], row["width"])
    return [_decode(row["image_png"]), _decode(row["mask_png"]), depth_picture(depth),
            _decode(row["normals_png"])]


def select_views(data: Path, meshes: int, views: int) -> pa.Table:
    """The first `views` views of the first `meshes` meshes (by mesh id) in committed shards."""
    shards = committed_shards(data, "render")
    if not shards:
        raise FileNotFoundError(f"{data} holds no committed render shards (run datagen render)")
    table = pa.concat_tables(schemas.read_shard(path, "render", list(COLUMNS)) for path in shards)
    chosen = sorted(set(table["mesh_id"].to_pylist()))[:meshes]
    table = table.filter(pc.and_(pc.is_in(table["mesh_id"], pa.array(chosen)),
                                 pc.less(table["view"], views)))
    return table.sort_by([("mesh_id", "ascending"), ("view", "ascending")])


def contact_sheet(data: Path, out: Path, meshes: int = 4, views: int = 4, tile: int = 160) -> int:
    """Write the sheet PNG to `out`; returns how many views it shows."""
    rows = select_views(data, meshes, views).to_pylist()
    cell = tile + LABEL_HEIGHT
    sheet = Image.new("RGB", (tile * len(PANELS), cell * len(rows)), "white")
    draw = ImageDraw.Draw(sheet)
    for index, row in enumerate(rows):
        top = index * cell
        label = (f"{row['mesh_id']}  view {row['view']}  {row['renderer']}  {row['projection']}"
                 "   rgb | mask | depth | normals")
        draw.text((4, top + 1), label, fill="black")
        for column, panel in enumerate(_panels(row)):
            sheet.paste(panel.resize((tile, tile), Image.BILINEAR),
                        (column * tile, top + LABEL_HEIGHT))
    out.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(out)
    return len(rows)
