"""Example deform-image inputs: handles inside the silhouette, one outstretched side raised."""

from __future__ import annotations

import numpy as np
import pytest

from pipelines.image.examples import RAISE, arm_raise, view_picture


def _figure() -> np.ndarray:
    """A stick figure 100 px tall: a body column, one arm reaching far to the right."""
    mask = np.zeros((120, 120), bool)
    mask[10:110, 50:62] = True  # head to feet
    mask[40:48, 62:110] = True  # the outstretched arm
    mask[40:48, 40:50] = True  # a short arm on the left
    return mask


def test_handles_lie_inside_and_the_far_arm_is_raised() -> None:
    mask = _figure()
    handles, targets = arm_raise(mask)
    assert all(mask[v, u] for u, v in handles)
    moved = np.flatnonzero(np.any(handles != targets, axis=1))
    assert len(moved) == 1 and handles[moved[0], 0] > 100  # the long arm, not the short one
    height = handles[:, 1].max() - handles[:, 1].min()
    assert targets[moved[0], 1] == pytest.approx(handles[moved[0], 1] - RAISE * height,
                                                 abs=RAISE * 10)


def test_a_speck_and_a_folder_without_renders_are_one_line_errors(tmp_path) -> None:
    speck = np.zeros((20, 20), bool)
    speck[5, 5] = True
    with pytest.raises(ValueError, match="too small"):
        arm_raise(speck)
    with pytest.raises(ValueError) as caught:
        view_picture(tmp_path)
    assert "\n" not in str(caught.value)
