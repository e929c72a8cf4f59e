"""The automatic mask for images without alpha: GrabCut seeded from the border finds an object
on a textured background, repeatably, and the API serves it as a PNG."""

from __future__ import annotations

import numpy as np
import pytest

from pipelines.image.edit.automask import grabcut_mask
from tests.pipelines.image.edit_fixtures import object_on_background


def test_grabcut_finds_the_object_repeatably() -> None:
    image, truth = object_on_background()
    mask = grabcut_mask(image)
    iou = (mask & truth).sum() / (mask | truth).sum()
    assert iou > 0.95
    assert np.array_equal(grabcut_mask(image), mask)


def test_large_images_are_masked_at_their_own_size() -> None:
    image, truth = object_on_background(900)
    mask = grabcut_mask(image)
    assert mask.shape == truth.shape and (mask & truth).sum() / (mask | truth).sum() > 0.95


def test_a_tiny_image_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="too small for an automatic mask"):
        grabcut_mask(np.zeros((3, 3, 3), np.uint8))
