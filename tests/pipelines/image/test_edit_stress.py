"""A bounded stress test of the edit server over loopback: 200 re-pose requests from 4
concurrent clients on two images, with 50 malformed requests among them. Every good request
must answer its own image's correct PNG, every bad one a 4xx with a one-line error, and the
server must still answer at the end. Traffic goes to 127.0.0.1 only; the test stops itself."""

from __future__ import annotations

import json
import threading
import time
from collections import Counter
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx2
import numpy as np
import pytest
import uvicorn

from pipelines.image.edit.app import build_app
from pipelines.image.edit.cli import listening_socket
from pipelines.image.edit.poses import pose_request
from pipelines.image.edit.sessions import SessionStore
from tests.pipelines.image.conftest import Scene
from tests.pipelines.image.edit_fixtures import decode, png, scene_pipeline, wait_ready

CLIENTS, GOOD, BAD = 4, 200, 50
# Distinct poses per image (each answer is checked against the pose's own expected image).
POSES = 6
TIMEOUT_S = 30.0


@pytest.fixture(scope="module")
def live(scene: Scene, laplacian_checkpoint: Path,
         tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, SessionStore]]:
    """The app served by uvicorn on 127.0.0.1 (a free port) in a thread."""
    store = SessionStore(scene_pipeline(scene, laplacian_checkpoint,
                                        tmp_path_factory.mktemp("mc")),
                         tmp_path_factory.mktemp("uploads"))
    sock = listening_socket("127.0.0.1", 0)
    server = uvicorn.Server(uvicorn.Config(build_app(store), log_level="warning"))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    while not server.started:
        time.sleep(0.05)
    yield f"http://127.0.0.1:{sock.getsockname()[1]}", store
    server.should_exit = True
    thread.join(timeout=TIMEOUT_S)


def _malformed(token: str, index: int) -> tuple[str, str, dict]:
    """The index-th of a cycle of bad requests: (method, path, httpx keyword arguments)."""
    kinds = [
        ("POST", f"/api/images/{token}/deform", {"content": b"{oops"}),
        ("POST", f"/api/images/{token}/deform", {"json": {"handles": [[1, 1]],
                                                          "targets": []}}),
        ("POST", f"/api/images/{token}/deform", {"json": {"handles": [[0, 0]],
                                                          "targets": [[0, 0]]}}),
        ("POST", "/api/images/unknown/deform", {"json": {"handles": [[1, 1]],
                                                         "targets": [[1, 1]]}}),
        ("POST", "/api/images", {"files": {"image": ("x.png", b"GIF89a but no")}}),
    ]
    return kinds[index % len(kinds)]


def test_concurrent_poses_and_malformed_requests(live: tuple[str, SessionStore],
                                                 scene: Scene) -> None:
    url, store = live
    rng = np.random.default_rng(0)
    with httpx2.Client(base_url=url, timeout=TIMEOUT_S) as client:
        tokens = [client.post("/api/images", files={"image": ("x", png(scene.picture.image))}
                              ).json()["id"] for _ in range(2)]
    for token in tokens:
        with httpx2.Client(base_url=url, timeout=TIMEOUT_S) as client:
            wait_ready(client, token)
    pixels = scene.pixels()
    handle_sets = [pixels[:3], pixels[2:]]  # each image its own handles
    poses = {}
    for image, (token, handles) in enumerate(zip(tokens, handle_sets, strict=True)):
        for k in range(POSES):
            targets = handles + rng.integers(-6, 7, size=handles.shape)
            body = {"handles": handles.tolist(), "targets": targets.tolist()}
            session = store.get(token)
            expected = session.pose(pose_request(json.dumps(body).encode(), session.size))
            poses[image, k] = (token, body, expected)
    jobs = [("good", i) for i in range(GOOD)] + [("bad", i) for i in range(BAD)]
    order = rng.permutation(len(jobs))
    jobs = [jobs[i] for i in order]
    counts: Counter = Counter()
    lock = threading.Lock()

    def client_work(worker: int) -> None:
        with httpx2.Client(base_url=url, timeout=TIMEOUT_S) as client:
            for kind, index in jobs[worker::CLIENTS]:
                if kind == "good":
                    token, body, expected = poses[index % 2, index % POSES]
                    answer = client.post(f"/api/images/{token}/deform", json=body)
                    ok = (answer.status_code == 200
                          and answer.headers["content-type"] == "image/png"
                          and np.array_equal(decode(answer.content), expected))
                else:
                    method, path, options = _malformed(tokens[0], index)
                    answer = client.request(method, path, **options)
                    error = answer.json().get("error", "")
                    ok = 400 <= answer.status_code < 500 and error and "\n" not in error
                with lock:
                    counts[kind, "ok" if ok else f"wrong {answer.status_code}"] += 1

    start = time.monotonic()
    with ThreadPoolExecutor(CLIENTS) as pool:
        list(pool.map(client_work, range(CLIENTS)))
    seconds = time.monotonic() - start
    with httpx2.Client(base_url=url, timeout=TIMEOUT_S) as client:
        assert client.get("/").status_code == 200
    print(f"stress: {dict(counts)} in {seconds:.1f} s from {CLIENTS} clients")
    assert counts == {("good", "ok"): GOOD, ("bad", "ok"): BAD}
