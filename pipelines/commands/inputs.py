"""Checks of the files a `popout` command is given, as one-line errors."""

from __future__ import annotations

from pathlib import Path


def require_file(path: Path, what: str) -> Path:
    """`path` when it is a file; else FileNotFoundError naming `what` it should have been."""
    if not path.is_file():
        raise FileNotFoundError(f"{what} {path} does not exist")
    return path
