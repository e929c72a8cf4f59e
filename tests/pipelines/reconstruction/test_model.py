"""The network: shapes, pixel alignment, and the texture branch leaving the shape network
alone (Tex-PIFu's frozen encoder)."""

from __future__ import annotations

import pytest
import torch

from pipelines.reconstruction.config import (
    LAYERED_PRESETS,
    RECON_PRESETS,
    LayeredModelConfig,
    ReconModelConfig,
)
from pipelines.reconstruction.layered_model import LayeredModel
from pipelines.reconstruction.model import ReconModel, sample_features
from tests.pipelines.reconstruction.conftest import TINY_MODEL


def _inputs(batch: int = 2, points: int = 10):
    generator = torch.Generator().manual_seed(0)
    images = torch.rand(batch, 4, 64, 64, generator=generator)
    ndc = torch.rand(batch, points, 3, generator=generator) * 2 - 1
    return images, ndc


def test_outputs_have_one_occupancy_per_stack_and_colours_in_the_unit_range() -> None:
    torch.manual_seed(0)
    model = ReconModel(TINY_MODEL)
    images, ndc = _inputs()
    features = model.encode(images)
    assert [tuple(m.shape) for m in features.shape] == [(2, 16, 16, 16)] * 2
    assert model.occupancy_logits(features, ndc).shape == (2, 2, 10)
    colours = model.colours(features, ndc)
    assert colours.shape == (2, 10, 3) and colours.min() >= 0 and colours.max() <= 1


def test_features_are_read_at_the_pixel_the_point_projects_to() -> None:
    feature_map = torch.zeros(1, 1, 8, 8)
    feature_map[0, 0, 2, 5] = 1.0
    # Pixel centre (column 5, row 2) of an 8-pixel-wide map in normalized coordinates.
    centre = torch.tensor([[[(5 + 0.5) / 4 - 1, (2 + 0.5) / 4 - 1, 0.3]]])
    assert float(sample_features(feature_map, centre)) == pytest.approx(1.0)
    assert float(sample_features(feature_map, centre + torch.tensor([0.25, 0, 0]))) == 0.0


def test_texture_loss_never_reaches_the_shape_network() -> None:
    torch.manual_seed(0)
    model = ReconModel(TINY_MODEL)
    images, ndc = _inputs()
    features = model.encode(images)
    model.colours(features, ndc).sum().backward()
    shape = [*model.shape_filter.parameters(), *model.occupancy_mlp.parameters()]
    assert all(p.grad is None for p in shape)
    assert any(p.grad is not None and p.grad.abs().sum() > 0
               for p in model.texture_filter.parameters())


def test_presets_have_the_parameter_counts_the_readme_quotes_and_bad_configs_are_refused(
        ) -> None:
    counts = {name: sum(p.numel() for p in ReconModel(RECON_PRESETS[name][0]).parameters())
              for name in ("cpu", "paper")}
    # README: "0.37 M parameters" (cpu), "21 M parameters" (paper), "0.50 M" (layers).
    assert counts == {"cpu": 373_320, "paper": 21_412_232}
    layered = LayeredModel(LAYERED_PRESETS["cpu"][0])
    assert sum(p.numel() for p in layered.parameters()) == 495_636
    with pytest.raises(ValueError, match="multiple of 4"):
        ReconModelConfig(image_size=66)
    with pytest.raises(ValueError, match="depth"):
        ReconModelConfig(image_size=16, depth=4)
    with pytest.raises(ValueError, match="even number"):
        LayeredModelConfig(layers=3)
    with pytest.raises(ValueError, match="norm must be one of"):
        LayeredModelConfig(norm="layer")
    batch = LayeredModel(LayeredModelConfig(norm="batch"))
    assert any(isinstance(m, torch.nn.BatchNorm2d) for m in batch.modules())
