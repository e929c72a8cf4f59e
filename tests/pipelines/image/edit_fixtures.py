"""The edit server over the image tests' scene: the capsule cross as its own reconstruction
(the reconstructor is the one slow part; tests/pipelines/image/test_edit_browser.py runs the
real one), with the real solvers, texture stand-in and every other step of `popout edit`."""

from __future__ import annotations

import io
import time
from functools import partial
from pathlib import Path

import numpy as np
from PIL import Image
from starlette.testclient import TestClient

from pipelines.evaluation.methods import SolverSettings
from pipelines.image.edit.sessions import READY, Pipeline
from pipelines.image.weights import LEARNED, MARCHING_CUBES, learned_solver, marching_cubes_solver
from pipelines.inference.predict import inference_settings, load_model
from tests.pipelines.image.conftest import Scene

SETTINGS = SolverSettings(workers=1)


def scene_pipeline(scene: Scene, checkpoint: Path, cache: Path) -> Pipeline:
    """The pipeline whose reconstruction of the scene's picture is the scene itself."""
    model, _ = load_model(checkpoint)
    return Pipeline(
        reconstruct=lambda picture: scene.recon,
        solvers={LEARNED: partial(learned_solver, model=model,
                                  inference=inference_settings(checkpoint), settings=SETTINGS),
                 MARCHING_CUBES: partial(marching_cubes_solver, settings=SETTINGS,
                                         cache_dir=cache)})


def png(image: np.ndarray) -> bytes:
    """An array as PNG bytes."""
    out = io.BytesIO()
    Image.fromarray(image).save(out, format="PNG")
    return out.getvalue()


def decode(data: bytes) -> np.ndarray:
    """PNG (or GIF first frame) bytes as an array."""
    return np.asarray(Image.open(io.BytesIO(data)))


def wait_ready(client: TestClient, token: str, marching: bool = False,
               timeout: float = 120.0) -> dict:
    """Poll the status until the image (and, with `marching`, its marching-cubes weights)
    is ready; the last status."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        status = client.get(f"/api/images/{token}").json()
        if status["status"] == READY and (not marching
                                          or status["weights"][MARCHING_CUBES] != "preparing"):
            return status
        assert status["status"] != "failed", status
        time.sleep(0.05)
    raise AssertionError(f"image {token} not ready after {timeout} s")


def object_on_background(size: int = 200, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A reddish ellipse with a hole-free blotchy texture on a noisy blue-grey background."""
    rng = np.random.default_rng(seed)
    rows, columns = np.mgrid[:size, :size]
    inside = ((columns - 0.55 * size) / (0.25 * size)) ** 2 + (
        (rows - 0.45 * size) / (0.33 * size)) ** 2 < 1
    background = np.array([90, 110, 140]) + rng.normal(0, 12, (size, size, 3))
    foreground = np.array([200, 80, 50]) + 30 * np.sin(columns / 7.0)[..., None] + rng.normal(
        0, 8, (size, size, 3))
    image = np.where(inside[..., None], foreground, background)
    return np.clip(image, 0, 255).astype(np.uint8), inside
