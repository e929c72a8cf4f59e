"""The layered reconstructor's plane-free depth term: blind to a view's tilt and offset in
depth, not to its relief."""

from __future__ import annotations

import torch

from pipelines.reconstruction.layer_loss import plane_free


def _grid(size: int) -> tuple[torch.Tensor, torch.Tensor]:
    axis = (torch.arange(size, dtype=torch.float64) + 0.5) * (2.0 / size) - 1
    return torch.meshgrid(axis, axis, indexing="ij")


def test_a_tilted_and_offset_error_is_removed_from_every_layer() -> None:
    y, x = _grid(16)
    plane = 0.3 * x - 0.2 * y + 0.5
    residual = plane.expand(2, 3, 16, 16).clone()
    valid = torch.zeros(2, 3, 16, 16, dtype=torch.float64)
    valid[:, :, 4:12, 3:13] = 1.0
    assert plane_free(residual, valid).abs().max() < 1e-6


def test_relief_survives_less_its_own_plane_and_hidden_pixels_do_not_count() -> None:
    y, x = _grid(16)
    bump = torch.exp(-(x**2 + y**2) / 0.1)
    valid = torch.zeros(1, 2, 16, 16, dtype=torch.float64)
    valid[..., 2:14, 2:14] = 1.0
    residual = torch.stack([bump, bump])[None] + 0.4 * x
    outside = residual.clone()
    outside[..., :2, :] = 100.0
    left = plane_free(residual, valid)
    assert torch.allclose(plane_free(outside, valid)[valid > 0], left[valid > 0])
    front = valid[0, 0] > 0
    basis = torch.stack([x[front], y[front], torch.ones_like(x[front])], 1)
    fit = torch.linalg.lstsq(basis, bump[front][:, None]).solution[:, 0]
    expected = bump - (fit[0] * x + fit[1] * y + fit[2])
    assert torch.allclose(left[0, 0][front], expected[front], atol=1e-8)
    assert left[0, 0][front].abs().mean() > 0.05
