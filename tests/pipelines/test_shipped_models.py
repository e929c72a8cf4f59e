"""The checkpoints under models/: present, small enough to ship, documented in models/README.md,
and the Laplacian network and the carving classifier as good on held-out bodies as when they
were shipped."""

from __future__ import annotations

import json

import pytest

from pipelines.carving.method import carving_method
from pipelines.deform.handles import farthest_point_handles
from pipelines.evaluation.methods import (
    BASELINES,
    SolverSettings,
    WeightMethod,
    ground_truth_method,
    learned_method,
)
from pipelines.evaluation.metrics import weight_l1
from pipelines.laplacian.checkpoints import load_checkpoint
from pipelines.reconstruction.evaluate import in_view_frame
from pipelines.reconstruction.inflation import InflatedSilhouette
from pipelines.reconstruction.metrics import inside, occupancy_iou
from pipelines.reconstruction.reconstruct import load_reconstructor, reconstruct_surface
from pipelines.shipped_models import DEFAULT_CARVING, DEFAULT_LAPLACIAN, DEFAULT_RECON, MODELS
from tests.fixtures.heldout import SHAPES, heldout_shape
from tests.fixtures.heldout_views import VIEWS, heldout_view

LIMIT_BYTES = 25 * 2**20
SETTINGS = SolverSettings(workers=1)


@pytest.mark.parametrize("path", [DEFAULT_RECON, DEFAULT_LAPLACIAN, DEFAULT_CARVING],
                         ids=lambda p: p.name)
def test_shipped_model_is_present_small_and_documented(path):
    assert path.is_file(), f"{path} is missing; models/README.md says how to make it"
    assert path.stat().st_size <= LIMIT_BYTES
    assert f"`{path.name}`" in (MODELS / "README.md").read_text()


# Occupancy IoU of the shipped reconstructor at the stored views' query points, measured when
# it was shipped (0.389 and 0.279; the inflated-silhouette floor scores 0.206 and 0.157).
RECON_IOU = {VIEWS[0]: 0.389, VIEWS[1]: 0.279}


@pytest.mark.parametrize("view", VIEWS, ids=lambda v: f"{v[0]}-{v[1]}")
def test_shipped_reconstructor_beats_the_floor_on_held_out_views(view) -> None:
    """On two held-out views the shipped model keeps its measured IoU (within 10%) and beats
    the no-learning floor (the silhouette inflated by its distance transform) by 0.05."""
    stored = heldout_view(*view)
    scores = {}
    for name, method in (("model", load_reconstructor(DEFAULT_RECON)),
                         ("floor", InflatedSilhouette())):
        surface = reconstruct_surface(stored.image, None, method)
        placed = in_view_frame(surface.mesh, stored.row, surface.camera, surface.box,
                               method.config.image_size)
        scores[name] = occupancy_iou(inside(placed, stored.query_points),
                                     stored.occupancy > 0)
    assert scores["model"] >= 0.9 * RECON_IOU[view]
    assert scores["model"] >= scores["floor"] + 0.05


def test_shipped_laplacian_is_calibrated():
    state = load_checkpoint(DEFAULT_LAPLACIAN)
    assert "inference" in state and json.loads(state["calibration"])


# Weight L1 (x100, 16 handles) of the shipped network (its calibrated 8 rotations) on the
# stored held-out shapes, measured when it was shipped (NMLap: 1.016 and 1.079); the bounds
# leave 15% for another machine.
MEASURED = {"subject-0008/pose-00": 0.412, "subject-0012/pose-02": 0.614}


def held_out_errors(mesh_id: str, methods: dict[str, WeightMethod]) -> dict[str, float]:
    """Weight L1 (x100, 16 handles) of each method, given the points only, on a stored
    held-out shape."""
    shape = heldout_shape(mesh_id)
    handles = farthest_point_handles(shape.points, 16, seed=0)
    truth = ground_truth_method(SETTINGS).prepare(shape)(handles)
    return {name: weight_l1(truth, method.prepare(shape.points_only())(handles))
            for name, method in methods.items()}


@pytest.mark.parametrize("mesh_id", SHAPES)
def test_shipped_laplacian_beats_nmlap_on_held_out_bodies(mesh_id: str) -> None:
    errors = held_out_errors(mesh_id, {
        "learned": learned_method(DEFAULT_LAPLACIAN, "cpu", SETTINGS),
        "nmlap": BASELINES["nmlap"](SETTINGS)})
    learned, nmlap = errors["learned"], errors["nmlap"]
    assert learned < 1.15 * MEASURED[mesh_id]
    assert learned < 0.8 * nmlap


# Weight L1 (x100, 16 handles) of the shipped carving classifier on the same shapes (the
# ball-pivoting Delaunay baseline: 0.466 and 0.727), measured when it was shipped and again
# since the points in no kept tet are joined at L's scale (0.120 before: one such point).
CARVING_MEASURED = {"subject-0008/pose-00": 0.115, "subject-0012/pose-02": 0.425}


@pytest.mark.parametrize("mesh_id", SHAPES)
def test_shipped_carving_beats_the_delaunay_baseline_on_held_out_bodies(mesh_id: str) -> None:
    errors = held_out_errors(mesh_id, {
        "carved": carving_method(DEFAULT_CARVING, SETTINGS),
        "delaunay": BASELINES["ball_pivoting_delaunay"](SETTINGS)})
    carved, delaunay = errors["carved"], errors["delaunay"]
    assert carved < 1.15 * CARVING_MEASURED[mesh_id]
    assert carved < delaunay
