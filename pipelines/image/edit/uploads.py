"""Uploaded images and masks: decoded as `popout deform-image` reads files, checked with
one-line errors, and kept only as files the server names itself in its temporary folder."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from pipelines.image.edit.errors import RequestError
from pipelines.image.image_io import Picture
from pipelines.reconstruction.crop import object_mask
from pipelines.reconstruction.images import read_image

# The largest image side the page edits: every pose rasterizes the whole image.
MAX_SIDE = 2048


def image_size(data: bytes, what: str) -> tuple[int, int]:
    """(width, height) from an upload's header, before anything is decoded; 400 when it is no
    image PIL reads, 413 when a side is over MAX_SIDE."""
    try:
        with Image.open(io.BytesIO(data)) as image:
            width, height = image.size
    except (UnidentifiedImageError, OSError, ValueError) as exc:
        raise RequestError(400, f"the {what} is not an image (PNG, JPEG, ...): {exc}") from exc
    if max(width, height) > MAX_SIDE:
        raise RequestError(413, f"the {what} is {width}x{height}; the page edits images of "
                           f"at most {MAX_SIDE} pixels a side: scale it down")
    return width, height


def store_picture(folder: Path, image: bytes, mask: bytes | None) -> Picture:
    """Write the upload into `folder` (names chosen here) and read it back as deform-image
    would read the same files: the mask if given, else the alpha channel is the object."""
    size = image_size(image, "image")
    folder.mkdir(parents=True)
    (folder / "image").write_bytes(image)
    pixels = _read(folder / "image", None, "image")
    if mask is not None:
        mask_size = image_size(mask, "mask")
        if mask_size != size:
            raise RequestError(400, f"the mask is {mask_size[0]}x{mask_size[1]} but the image "
                               f"is {size[0]}x{size[1]}")
        (folder / "mask").write_bytes(mask)
        grey = _read(folder / "mask", "L", "mask")
    elif pixels.shape[2] == 4:
        grey = pixels[..., 3]
    else:
        raise RequestError(400, "the image has no alpha channel: send the object's mask with "
                           "it (POST /api/masks makes one)")
    binary = object_mask(grey)
    if not binary.any() or binary.all():
        raise RequestError(400, f"the object's mask covers {'none' if not binary.any() else 'all'}"
                           " of the image")
    return Picture(pixels, binary, mask is not None)


def decode_rgb(data: bytes) -> np.ndarray:
    """An upload as (H, W, 3) uint8 RGB (for the automatic mask)."""
    image_size(data, "image")
    try:
        with Image.open(io.BytesIO(data)) as image:
            return np.asarray(image.convert("RGB"))
    except (UnidentifiedImageError, OSError, ValueError) as exc:
        raise RequestError(400, f"the image is not readable: {exc}") from exc


def _read(path: Path, mode: str | None, what: str) -> np.ndarray:
    """`read_image` of a stored upload, its errors as a 400 that names no server path."""
    try:
        return read_image(path, mode)
    except ValueError as exc:
        reason = str(exc).split(": ", 1)[-1]
        raise RequestError(400, f"the {what} is not readable: {reason}") from exc
