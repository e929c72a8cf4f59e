"""The JSON of a pose request, checked: handle pixels, their targets and the weight source."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from pipelines.image.edit.errors import RequestError
from pipelines.image.weights import LEARNED, WEIGHT_SOURCES

# Bounds that keep one request's work small: handles per request, GIF frames.
MAX_HANDLES = 64
MAX_FRAMES = 48
DEFAULT_FRAMES = 12


@dataclass(frozen=True)
class PoseRequest:
    """Handle pixels [h, 2] (u, v), targets [h, 3] (u, v, dz), the weight source and, for a
    motion, the frame count."""

    pixels: np.ndarray
    targets: np.ndarray
    source: str
    frames: int = 1


def parse_json(body: bytes) -> dict[str, Any]:
    """A request body as a JSON object, or a 400 saying what is wrong with it."""
    try:
        value = json.loads(body)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RequestError(400, f"malformed JSON: {exc}") from exc
    if not isinstance(value, dict):
        raise RequestError(400, "the body must be a JSON object")
    return value


def pose_request(body: bytes, size: tuple[int, int], motion: bool = False,
                 targets: bool = True) -> PoseRequest:
    """The pose of a deform (or, with `motion`, a GIF; without `targets`, a weights) request
    for an image of `size` (width, height)."""
    value = parse_json(body)
    known = {"handles", "weights"} | ({"targets"} if targets else set()) | (
        {"frames"} if motion else set())
    unknown = sorted(set(value) - known)
    if unknown:
        raise RequestError(400, f"unknown fields {unknown}; expected {sorted(known)}")
    pixels = _points(value.get("handles"), "handles", (2,), size)
    if len(pixels) > MAX_HANDLES:
        raise RequestError(400, f"{len(pixels)} handles; at most {MAX_HANDLES}")
    if len(np.unique(pixels, axis=0)) != len(pixels):
        raise RequestError(400, "two handles are the same pixel; give distinct handles")
    moved = np.c_[pixels, np.zeros(len(pixels))]
    if targets:
        moved = _points(value.get("targets"), "targets", (2, 3), size)
        if len(moved) != len(pixels):
            raise RequestError(400, f"{len(pixels)} handles but {len(moved)} targets; give one "
                               "target per handle")
    source = value.get("weights", LEARNED)
    if source not in WEIGHT_SOURCES:
        raise RequestError(400, f"unknown weights {source!r}; choose one of "
                           f"{list(WEIGHT_SOURCES)}")
    frames = value.get("frames", DEFAULT_FRAMES) if motion else 1
    if motion and (isinstance(frames, bool) or not isinstance(frames, int)
                   or not 2 <= frames <= MAX_FRAMES):
        raise RequestError(400, f"frames must be an integer from 2 to {MAX_FRAMES}")
    return PoseRequest(pixels, moved, source, frames)


def _points(value: Any, name: str, widths: tuple[int, ...], size: tuple[int, int]) -> np.ndarray:
    """A non-empty list of [u, v] (or [u, v, dz] where 3 is in `widths`) finite numbers within
    a few image sizes of the image, as an [h, 3] array (dz 0 when not given)."""
    shapes = " or ".join("[" + ", ".join(["u", "v", "dz"][:w]) + "]" for w in widths)
    if not isinstance(value, list) or not value:
        raise RequestError(400, f"{name} must be a non-empty list of {shapes}")
    rows = []
    for index, item in enumerate(value):
        numeric = isinstance(item, list) and all(
            isinstance(x, int | float) and not isinstance(x, bool) for x in item)
        if not numeric or len(item) not in widths or not all(math.isfinite(x) for x in item):
            raise RequestError(400, f"{name}[{index}] must be {shapes} of finite numbers")
        rows.append([*item, 0.0][:3])
    array = np.array(rows, dtype=np.float64)
    reach = 4 * max(size)
    if np.abs(array).max() > reach:
        raise RequestError(400, f"{name} reach {np.abs(array).max():g} pixels; stay within "
                           f"{reach} of the image")
    return array if 3 in widths else array[:, :2]
