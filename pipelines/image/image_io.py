"""Reading the input picture and the object's mask, writing the PNG and the GIF."""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from pipelines.reconstruction.crop import object_mask
from pipelines.reconstruction.images import read_image

# Milliseconds per GIF frame.
FRAME_MS = 80


@dataclass(frozen=True)
class Picture:
    """An input image as read, (H, W, 3) or (H, W, 4) uint8, the object's mask (H, W) bool,
    and whether that mask came from a mask file rather than the alpha channel."""

    image: np.ndarray
    mask: np.ndarray
    mask_given: bool = False

    @property
    def rgb(self) -> np.ndarray:
        """The colour channels (H, W, 3)."""
        return self.image[..., :3]

    @property
    def has_alpha(self) -> bool:
        """Whether the input had an alpha channel (then the output has one too)."""
        return self.image.shape[2] == 4

    @property
    def reconstructor_mask(self) -> np.ndarray | None:
        """The mask to hand the reconstructor: none when the object is the alpha channel, so
        that it sees the soft coverage it was trained on."""
        return self.mask if self.mask_given or not self.has_alpha else None


def read_picture(path: Path, mask_path: Path | None = None) -> Picture:
    """The image and the object's mask: `mask_path` if given, else the image's alpha channel;
    an image with neither, or a mask that is empty, full or of another size, is an error."""
    image = read_image(path)
    if mask_path is not None:
        grey = read_image(mask_path, "L")
        if grey.shape != image.shape[:2]:
            raise ValueError(f"mask {mask_path} is {grey.shape[1]}x{grey.shape[0]} but image "
                             f"{path} is {image.shape[1]}x{image.shape[0]}")
    elif image.shape[2] == 4:
        grey = image[..., 3]
    else:
        raise ValueError(f"image {path} has no alpha channel; give the object's mask with "
                         "--mask MASK.png")
    mask = object_mask(grey)
    if not mask.any() or mask.all():
        raise ValueError(f"the object's mask ({mask_path or 'alpha of ' + str(path)}) covers "
                         f"{'none' if not mask.any() else 'all'} of the image")
    return Picture(image, mask, mask_path is not None)


def with_alpha(rgb: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
    """RGB (H, W, 3) uint8, with the mask as its alpha channel when one is given."""
    if mask is None:
        return rgb
    return np.dstack([rgb, np.where(mask, 255, 0).astype(np.uint8)])


def write_png(path: Path, image: np.ndarray) -> None:
    """Write an RGB or RGBA uint8 array as a PNG, making the folder."""
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(image).save(path, format="PNG")


def write_gif(path: Path, frames: list[np.ndarray]) -> None:
    """Write frames as a looping GIF (`gif_bytes`), making the folder."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(gif_bytes(frames))


def gif_bytes(frames: list[np.ndarray]) -> bytes:
    """Frames (RGB, or RGBA composited over white: GIF has no partial transparency) as the
    bytes of a looping GIF."""
    flat = [frame if frame.shape[2] == 3 else np.round(
        frame[..., :3] * (frame[..., 3:] / 255.0) + 255.0 * (1 - frame[..., 3:] / 255.0)
    ).astype(np.uint8) for frame in frames]
    first, *rest = (Image.fromarray(frame) for frame in flat)
    out = io.BytesIO()
    first.save(out, format="GIF", save_all=True, append_images=rest, duration=FRAME_MS, loop=0)
    return out.getvalue()
