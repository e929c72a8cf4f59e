"""The HTTP API of `popout edit` over a known reconstruction: what a pose answers, that it is
deform-image's image, the weights cache, isolated sessions, and a one-line 4xx for every bad
request."""

from __future__ import annotations

import io
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from starlette.testclient import TestClient

from pipelines.image.deformation import deform_image
from pipelines.image.edit.app import MEGABYTE, build_app
from pipelines.image.edit.sessions import SessionStore
from pipelines.image.pixel_handles import PixelHandles
from pipelines.image.weights import learned_solver
from pipelines.inference.predict import inference_settings, load_model
from tests.pipelines.image.conftest import Scene
from tests.pipelines.image.edit_fixtures import (
    SETTINGS,
    decode,
    object_on_background,
    png,
    scene_pipeline,
    wait_ready,
)


@dataclass(frozen=True)
class Server:
    client: TestClient
    store: SessionStore
    folder: Path


@pytest.fixture(scope="module")
def server(scene: Scene, laplacian_checkpoint: Path,
           tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """A client of the app over a session store in a fresh folder (limit 1 MB)."""
    folder = tmp_path_factory.mktemp("edit-uploads")
    store = SessionStore(scene_pipeline(scene, laplacian_checkpoint,
                                        tmp_path_factory.mktemp("mc")), folder)
    with TestClient(build_app(store, max_upload_bytes=MEGABYTE)) as client:
        yield Server(client, store, folder)


@pytest.fixture(scope="module")
def image_id(server: Server, scene: Scene) -> str:
    client = server.client
    answer = client.post("/api/images", files={"image": ("x.png", png(scene.picture.image))})
    assert answer.status_code == 201, answer.text
    height, width = scene.picture.mask.shape
    assert answer.json()["width"] == width and answer.json()["height"] == height
    wait_ready(client, answer.json()["id"], marching=True)
    return answer.json()["id"]


def _pose(scene: Scene, offset: tuple[float, float] = (0, 0), source: str = "learned",
          moved: slice = slice(None)) -> dict:
    """The scene's handles, the `moved` ones displaced by `offset` pixels."""
    pixels = scene.pixels()
    targets = pixels.copy()
    targets[moved] += offset
    return {"handles": pixels.tolist(), "targets": targets.tolist(), "weights": source}


def test_the_page_and_its_files_are_served(server: Server) -> None:
    client = server.client
    page = client.get("/")
    assert page.status_code == 200 and "popout edit" in page.text
    assert client.get("/static/js/main.js").headers["content-type"].startswith("text/javascript")
    assert client.get("/static/vendor/three/three.module.js").status_code == 200
    for path in ("/static/../app.py", "/static/%2e%2e/app.py", "/static//etc/passwd",
                 "/static/js/../../app.py", "/nowhere"):
        answer = client.get(path)
        assert answer.status_code == 404 and set(answer.json()) == {"error"}, path


def test_a_pose_is_deform_images_image(server: Server, image_id: str,
                                       scene: Scene, laplacian_checkpoint: Path) -> None:
    client = server.client
    pose = _pose(scene, (4, -2))
    pose["targets"][0][2:] = [3.0]
    answer = client.post(f"/api/images/{image_id}/deform", json=pose)
    assert answer.status_code == 200 and answer.headers["content-type"] == "image/png"
    model, _ = load_model(laplacian_checkpoint)
    targets = np.array([[*t, 0.0][:3] for t in pose["targets"]])
    pixels = np.array(pose["handles"], dtype=float)
    expected = deform_image(scene.picture, scene.recon,
                            PixelHandles(Path("h"), pixels, np.arange(1, len(pixels) + 1)),
                            targets, lambda recon: learned_solver(
                                recon, model, inference_settings(laplacian_checkpoint),
                                SETTINGS))
    assert np.array_equal(decode(answer.content), expected.frames[-1])


def test_both_weight_sources_the_motion_and_the_3d_view(server: Server,
                                                        image_id: str, scene: Scene) -> None:
    client = server.client
    height, width = scene.picture.mask.shape
    frames = {}
    for source in ("learned", "marching_cubes"):
        pose = _pose(scene, (0, -6), source, slice(0, 1))
        answer = client.post(f"/api/images/{image_id}/deform", json=pose)
        assert answer.status_code == 200, answer.text
        frames[source] = decode(answer.content)
        assert frames[source].shape == (height, width, 4)
    assert not np.array_equal(frames["learned"], frames["marching_cubes"])
    gif = client.post(f"/api/images/{image_id}/motion", json={**_pose(scene, (3, 0)),
                                                               "frames": 4})
    assert gif.headers["content-type"] == "image/gif"
    with Image.open(io.BytesIO(gif.content)) as motion:
        assert motion.n_frames == 4
    weights = client.post(f"/api/images/{image_id}/weights",
                          json={"handles": scene.pixels().tolist()}).json()
    points = client.get(f"/api/images/{image_id}/points").json()
    assert len(weights["weights"]) == len(points["points"]) == len(scene.recon.points)
    assert np.allclose(np.sum(weights["weights"], axis=1), 1, atol=1e-3)


def test_weights_are_cached_per_handle_set(server: Server, image_id: str,
                                           scene: Scene) -> None:
    client = server.client
    session = server.store.get(image_id)
    handles = scene.pixels()[:3]
    before = len(session.rigs)
    for offset in ((1, 0), (2, 0), (3, 1)):
        pose = {"handles": handles.tolist(), "targets": (handles + offset).tolist()}
        assert client.post(f"/api/images/{image_id}/deform", json=pose).status_code == 200
    assert len(session.rigs) == before + 1
    rig = next(reversed(session.rigs.values()))
    assert np.array_equal(rig.pixels, handles) and rig.weights.shape[1] == 3


def test_bad_requests_are_one_line_4xx(server: Server, image_id: str,
                                       scene: Scene) -> None:
    client = server.client
    url = f"/api/images/{image_id}/deform"
    pose = _pose(scene)
    cases = [
        (client.get("/api/images/nope"), 404, "no image with id"),
        (client.post("/api/images/nope/deform", json=pose), 404, "no image with id"),
        (client.post("/api/images", files={"image": ("x.png", b"not an image")}), 400,
         "is not an image"),
        (client.post("/api/images", data={"image": "text"}), 400, "multipart"),
        (client.post("/api/images", files={"picture": ("x.png", png(scene.picture.image))}),
         400, "no file field 'image'"),
        (client.post("/api/images", files={"image": ("x.png", png(scene.picture.rgb))}), 400,
         "has no alpha channel"),
        (client.post("/api/images", files={"image": ("x.png", bytes(2 * MEGABYTE))}), 413,
         "limit is 1 MB"),
        (client.post(url, content=b"{not json"), 400, "malformed JSON"),
        (client.post(url, content=b"[1, 2]"), 400, "must be a JSON object"),
        (client.post(url, json={**pose, "targets": pose["targets"][:-1]}), 400,
         "5 handles but 4 targets"),
        (client.post(url, json={**pose, "handles": [[2, 2], *pose["handles"][1:]]}), 422,
         "handle 1 at pixel (2, 2) is off the object"),
        (client.post(url, json={**pose, "handles": [pose["handles"][0]] * 5}), 400,
         "same pixel"),
        (client.post(url, json={**pose, "weights": "psychic"}), 400, "unknown weights"),
        (client.post(url, json={**pose, "targets": [["a", 1]] * 5}), 400, "finite numbers"),
        (client.post(url, json={**pose, "targets": [[1e9, 1]] * 5}), 400, "stay within"),
        (client.post(url, json={**pose, "path": "/etc/passwd"}), 400, "unknown fields"),
        (client.post(url, json={"handles": []}), 400, "non-empty list"),
        (client.get(url), 405, "Method Not Allowed"),
        (client.post(f"/api/images/{image_id}/motion", json={**pose, "frames": 1000}), 400,
         "frames must be"),
    ]
    for answer, status, text in cases:
        body = answer.json()
        assert answer.status_code == status and set(body) == {"error"}, (answer, body)
        assert text in body["error"] and "\n" not in body["error"], body


def test_sessions_are_isolated_and_uploads_stay_in_the_folder(
        server: Server, image_id: str, scene: Scene) -> None:
    client, folder = server.client, server.folder
    other = client.post("/api/images", files={"image": ("../../x.png",
                                                        png(scene.picture.image))}).json()["id"]
    assert other != image_id and len(other) >= 16
    wait_ready(client, other)
    moved = client.post(f"/api/images/{other}/deform", json=_pose(scene, (6, 0))).content
    mine = client.post(f"/api/images/{image_id}/deform", json=_pose(scene)).content
    assert not np.array_equal(decode(moved), decode(mine))
    assert sorted(p.name for p in (folder / other).iterdir()) == ["image"]
    assert {p.parent for p in folder.rglob("*") if p.is_file()} <= {
        folder / image_id, folder / other}


def test_an_automatic_mask_for_an_image_without_alpha(server: Server) -> None:
    image, truth = object_on_background()
    answer = server.client.post("/api/masks", files={"image": ("photo.png", png(image))})
    assert answer.status_code == 200 and answer.headers["content-type"] == "image/png"
    mask = decode(answer.content) > 127
    assert (mask & truth).sum() / (mask | truth).sum() > 0.95
