"""The text files of `popout deform`: handles and their targets, checked with one-line errors.

Handles file: one handle per line, either a point index (one integer) or a position "x y z"
snapped to the nearest input point; all lines of one kind. Targets file: one line per handle,
in the handles' order, either a target position "x y z" (the handle is translated there) or
12 numbers, a row-major 3 x 4 affine transform [R | t] applied as R p + t. Blank lines and
lines starting with '#' are skipped; numbers may be separated by spaces, tabs or commas.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree


class HandleFileError(ValueError):
    """A handles or targets file is missing or malformed."""


def numbered_lines(path: Path, what: str) -> list[tuple[int, list[str]]]:
    """(1-based line number, tokens) of a file's meaningful lines, for errors that name a line."""
    if not path.is_file():
        raise HandleFileError(f"{what} file {path} does not exist")
    lines = [(number, line.split("#")[0].replace(",", " ").split())
             for number, line in enumerate(path.read_text().splitlines(), start=1)]
    lines = [(number, tokens) for number, tokens in lines if tokens]
    if not lines:
        raise HandleFileError(f"{what} file {path} holds no lines")
    return lines


def _numbers(path: Path, what: str) -> list[list[str]]:
    """The token lists of a file's meaningful lines."""
    return [tokens for _, tokens in numbered_lines(path, what)]


def parse_floats(path: Path, lines: list[list[str]], width: int, what: str) -> np.ndarray:
    """The lines as a [len(lines), width] float array of finite numbers."""
    try:
        values = np.array([[float(t) for t in tokens] for tokens in lines])
    except ValueError as exc:
        raise HandleFileError(f"{what} file {path}: {exc}") from exc
    if values.shape[1] != width or not np.all(np.isfinite(values)):
        raise HandleFileError(f"{what} file {path}: expected {width} finite numbers per line")
    return values


def read_handles(path: Path, points: np.ndarray) -> np.ndarray:
    """Handle point indices [h] from a handles file (indices, or positions snapped to the
    nearest of `points`)."""
    lines = _numbers(path, "handles")
    widths = {len(tokens) for tokens in lines}
    if widths == {1}:
        try:
            indices = np.array([int(tokens[0]) for tokens in lines])
        except ValueError as exc:
            raise HandleFileError(f"handles file {path}: one-number lines must be point "
                                  f"indices ({exc})") from exc
        bad = indices[(indices < 0) | (indices >= len(points))]
        if len(bad):
            raise HandleFileError(f"handles file {path}: index {bad[0]} is outside the "
                                  f"{len(points)} input points")
    elif widths == {3}:
        positions = parse_floats(path, lines, 3, "handles")
        indices = cKDTree(points).query(positions)[1]
    else:
        raise HandleFileError(f"handles file {path}: each line must be one point index or "
                              f"three coordinates 'x y z', all lines alike")
    if len(np.unique(indices)) != len(indices):
        raise HandleFileError(f"handles file {path}: two handles are the same point; "
                              f"give distinct points")
    return indices.astype(np.int64)


def read_targets(path: Path, count: int) -> np.ndarray:
    """Targets of `count` handles: positions [h, 3] or affine transforms [h, 3, 4]."""
    lines = _numbers(path, "targets")
    if len(lines) != count:
        raise HandleFileError(f"targets file {path} has {len(lines)} lines but there are "
                              f"{count} handles; give one line per handle")
    widths = {len(tokens) for tokens in lines}
    if widths == {3}:
        return parse_floats(path, lines, 3, "targets")
    if widths == {12}:
        return parse_floats(path, lines, 12, "targets").reshape(count, 3, 4)
    raise HandleFileError(f"targets file {path}: each line must be 'x y z' or 12 numbers of a "
                          f"3x4 affine transform, all lines alike")
