"""Pictures of a benchmark run: weight heat maps per handle and deformed shapes side by side
with the reference deformation (matplotlib, Agg backend, PNG)."""

from __future__ import annotations

import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen before pyplot loads)
import numpy as np  # noqa: E402

from pipelines.evaluation.protocol import REFERENCE, EvalResult, ShapeDetail  # noqa: E402

PANEL_INCHES = 2.6
POINT_SIZE = 2.0
# Front view of the characters (Z up, facing -Y); zoom fills the panel that mplot3d pads.
VIEW = {"elev": 10.0, "azim": -90.0}
ZOOM = 1.6


def _safe_name(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text)


def _scatter(ax: plt.Axes, points: np.ndarray, values: np.ndarray | None, title: str,
             vmax: float = 1.0, cmap: str = "viridis") -> matplotlib.collections.PathCollection:
    """One 3D panel of points, coloured by `values` (grey when None), equal axes."""
    colours = {"c": "0.7"} if values is None else {"c": values, "cmap": cmap, "vmin": 0.0,
                                                    "vmax": vmax}
    drawn = ax.scatter(points[:, 0], points[:, 1], points[:, 2], s=POINT_SIZE, linewidths=0,
                       **colours)
    low, high = points.min(0), points.max(0)
    centre, half = (low + high) / 2, (high - low).max() / 2
    for axis, c in zip("xyz", centre, strict=True):
        getattr(ax, f"set_{axis}lim")(c - half, c + half)
    ax.view_init(**VIEW)
    ax.set_box_aspect((1, 1, 1), zoom=ZOOM)
    ax.set_axis_off()
    ax.set_title(title, fontsize=8)
    return drawn


def _colorbar(fig: plt.Figure, drawn: matplotlib.collections.PathCollection, label: str
              ) -> None:
    """Tight panels with the colour bar in a strip on the right."""
    fig.subplots_adjust(left=0.0, right=0.9, bottom=0.0, top=0.9, wspace=0.0, hspace=0.1)
    fig.colorbar(drawn, cax=fig.add_axes((0.92, 0.15, 0.015, 0.65)), label=label)


def _methods_with(detail: ShapeDetail, count: int, order: list[str]) -> list[str]:
    return [m for m in [REFERENCE, *order] if (m, count) in detail.weights]


def weight_figure(detail: ShapeDetail, count: int, methods: list[str], path: Path,
                  shown_handles: int = 3) -> None:
    """Rows of methods (the reference first), columns of a few handles: each point coloured by
    its weight for that handle, the handle itself as a red star."""
    names = _methods_with(detail, count, methods)
    handles = detail.handles[count][:shown_handles]
    fig = plt.figure(figsize=(PANEL_INCHES * len(handles), PANEL_INCHES * len(names)))
    drawn = None
    for r, name in enumerate(names):
        for c, handle in enumerate(handles):
            ax = fig.add_subplot(len(names), len(handles), r * len(handles) + c + 1,
                                 projection="3d")
            column = int(np.flatnonzero(detail.handles[count] == handle)[0])
            drawn = _scatter(ax, detail.points, detail.weights[name, count][:, column],
                             f"{name}, handle {c}")
            ax.scatter(*detail.points[handle], c="red", marker="*", s=60)
    _colorbar(fig, drawn, "weight")
    fig.suptitle(f"{detail.mesh_id}: weights, {count} handles", fontsize=10)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def deformation_figure(detail: ShapeDetail, count: int, methods: list[str], path: Path) -> None:
    """The rest shape with handles (red) and targets (blue), the reference deformation, and
    each method's deformation coloured by each point's distance to its reference position."""
    names = _methods_with(detail, count, methods)
    reference = detail.deformed[REFERENCE, count]
    errors = {n: np.linalg.norm(detail.deformed[n, count] - reference, axis=1) for n in names}
    vmax = max(float(e.max()) for e in errors.values()) or 1.0
    fig = plt.figure(figsize=(PANEL_INCHES * (len(names) + 1), PANEL_INCHES + 0.6))
    ax = fig.add_subplot(1, len(names) + 1, 1, projection="3d")
    _scatter(ax, detail.points, None, "rest: handles, targets")
    handles, targets = detail.points[detail.handles[count]], detail.targets[count]
    ax.scatter(*handles.T, c="red", s=10)
    ax.scatter(*targets.T, c="blue", s=10)
    for start, stop in zip(handles, targets, strict=True):
        ax.plot(*np.stack([start, stop]).T, c="blue", linewidth=0.8)
    drawn = None
    for i, name in enumerate(names):
        ax = fig.add_subplot(1, len(names) + 1, i + 2, projection="3d")
        if name == REFERENCE:
            _scatter(ax, reference, None, "reference deformation")
            continue
        drawn = _scatter(ax, detail.deformed[name, count], errors[name], name, vmax, "magma")
    if drawn is not None:
        _colorbar(fig, drawn, "distance to reference position")
    fig.suptitle(f"{detail.mesh_id}: first deformation, {count} handles", fontsize=10)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def write_figures(result: EvalResult, out: Path) -> list[Path]:
    """Both pictures for every kept shape and handle count, under `out`; returns the files."""
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for detail in result.details:
        for count in result.config.handle_counts:
            stem = f"{_safe_name(detail.mesh_id)}_h{count}"
            weights, deformed = out / f"{stem}_weights.png", out / f"{stem}_deformed.png"
            weight_figure(detail, count, result.methods, weights)
            deformation_figure(detail, count, result.methods, deformed)
            written += [weights, deformed]
    return written
