"""Reading a user's image (and its mask) into arrays, for every image command."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError


def read_image(path: Path, mode: str | None = None) -> np.ndarray:
    """An image file as uint8: (H, W, 4) when it has transparency, else (H, W, 3); or in the
    PIL `mode` given ("L" for masks). A missing or unreadable file is a one-line error."""
    if not Path(path).is_file():
        raise FileNotFoundError(f"image {path} does not exist")
    try:
        with Image.open(path) as image:
            if mode is None:
                transparent = image.mode in ("RGBA", "LA", "PA") or "transparency" in image.info
                mode = "RGBA" if transparent else "RGB"
            return np.asarray(image.convert(mode))
    except (UnidentifiedImageError, OSError) as exc:
        raise ValueError(f"cannot read image {path}: {exc}") from exc


def decode_png(data: bytes) -> np.ndarray:
    """An 8-bit image from PNG bytes (a render shard's image, mask or layer column)."""
    return np.asarray(Image.open(io.BytesIO(data)))
