"""Seconds the `popout edit` page waits for, over real HTTP on 127.0.0.1, on an anny body at
512 x 512 reconstructed by the shipped models: the re-pose of a drag (same handles, weights
cached: rasterize the moved mesh, colour, composite, encode the PNG) and the add-handle
request (a new handle set: lift the handles, solve BBW for all of them, then one pose).

    .venv/bin/python tests/benchmarks/bench_edit.py [--size 512] [--handles 8] [--poses 30]
        [--tet-quality default] [--seed 0]

Issue 22 asks for at most 0.2 s per re-pose at 512^2 and at most 2 s per added handle at about
3k points, on 2 cores. The machine may be shared: the figures are wall-clock medians, printed
with the load average, and the drawing's CPU time says what it costs without contention.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import threading
import time
from functools import partial
from pathlib import Path

import httpx2
import numpy as np
import uvicorn

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))
os.environ.setdefault("ANNY_CACHE_DIR", str(REPO / ".cache/anny"))
os.environ.setdefault("WARP_CACHE_PATH", str(REPO / ".cache/warp"))

from pipelines.command_flags import IMAGE_HANDLE_PIN  # noqa: E402
from pipelines.evaluation.methods import SolverSettings  # noqa: E402
from pipelines.image.deformation import pose as draw_posed  # noqa: E402
from pipelines.image.edit.app import FAST_PNG, build_app, png_bytes  # noqa: E402
from pipelines.image.edit.cli import listening_socket  # noqa: E402
from pipelines.image.edit.poses import pose_request  # noqa: E402
from pipelines.image.edit.sessions import Pipeline, SessionStore  # noqa: E402
from pipelines.image.weights import (  # noqa: E402
    LEARNED,
    MARCHING_CUBES,
    learned_solver,
    marching_cubes_solver,
)
from pipelines.inference.predict import inference_settings, load_model  # noqa: E402
from pipelines.reconstruction.reconstruct import load_reconstructor, reconstruct  # noqa: E402
from pipelines.shipped_models import DEFAULT_LAPLACIAN, DEFAULT_RECON  # noqa: E402
from tests.benchmarks.bench_image import body_picture, handle_pixels  # noqa: E402
from tests.pipelines.image.edit_fixtures import png  # noqa: E402


def shipped_pipeline(tet_quality: str, tets: Path) -> Pipeline:
    """`popout edit`'s pipeline with the shipped models and default solver settings (each
    handle pinning `IMAGE_HANDLE_PIN` points, as the command does)."""
    recon_model = load_reconstructor(DEFAULT_RECON)
    model, _ = load_model(DEFAULT_LAPLACIAN)
    settings = SolverSettings()
    return Pipeline(
        lambda picture: reconstruct(picture.image, picture.reconstructor_mask, recon_model,
                                    tet_quality=tet_quality, tet_cache=tets),
        {LEARNED: partial(learned_solver, model=model,
                          inference=inference_settings(DEFAULT_LAPLACIAN), settings=settings,
                          pin=IMAGE_HANDLE_PIN),
         MARCHING_CUBES: partial(marching_cubes_solver, settings=settings, cache_dir=tets,
                                 pin=IMAGE_HANDLE_PIN)})


def serve(store: SessionStore) -> tuple[str, uvicorn.Server, threading.Thread]:
    """The app on 127.0.0.1 (a free port), in a thread."""
    sock = listening_socket("127.0.0.1", 0)
    server = uvicorn.Server(uvicorn.Config(build_app(store), log_level="warning"))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    while not server.started:
        time.sleep(0.05)
    return f"http://127.0.0.1:{sock.getsockname()[1]}", server, thread


def timed_post(client: httpx2.Client, path: str, body: dict) -> float:
    """Seconds from sending a POST to having its whole answer (which must be a 200)."""
    start = time.perf_counter()
    answer = client.post(path, json=body)
    seconds = time.perf_counter() - start
    if answer.status_code != 200:
        raise SystemExit(f"{path}: {answer.status_code} {answer.text}")
    return seconds


def summary(seconds: list[float]) -> str:
    return (f"median {np.median(seconds):.3f} s, 90th percentile "
            f"{np.percentile(seconds, 90):.3f} s, max {max(seconds):.3f} s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=512)
    parser.add_argument("--handles", type=int, default=8)
    parser.add_argument("--poses", type=int, default=30, help="re-poses of one drag")
    parser.add_argument("--tet-quality", default="default")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-edit-") as folder:
        scratch = Path(folder)
        _, _, _, picture = body_picture(scratch / "meshes", args.size, args.seed)
        store = SessionStore(shipped_pipeline(args.tet_quality, scratch / "tets"),
                             scratch / "uploads")
        url, server, thread = serve(store)
        with httpx2.Client(base_url=url, timeout=600) as client:
            start = time.perf_counter()
            token = client.post("/api/images", files={"image": ("body.png", png(
                picture.image))}).json()["id"]
            while client.get(f"/api/images/{token}").json()["status"] == "reconstructing":
                time.sleep(0.2)
            session = store.get(token)
            rest, _ = session.ready()
            points = len(rest.recon.points)
            print(f"anny body at {args.size} x {args.size}: ready in "
                  f"{time.perf_counter() - start:.1f} s (reconstruct, learned operator, rest "
                  f"pose); {len(rest.recon.points)} points, {len(rest.sheet.faces)} front-sheet "
                  f"and {len(rest.hidden.faces)} hidden-surface triangles")
            pixels, _ = handle_pixels(picture.mask, args.handles, args.seed)
            path = f"/api/images/{token}/deform"
            adding = []
            for count in range(1, args.handles + 1):
                handles = pixels[:count].tolist()
                adding.append(timed_post(client, path, {"handles": handles,
                                                        "targets": handles}))
            print(f"add a handle (BBW for all handles, then one pose), 1..{args.handles} "
                  "handles: " + ", ".join(f"{s:.2f}" for s in adding) + " s")
            rng = np.random.default_rng(args.seed)
            drag = np.cumsum(rng.normal(0, 1.5, size=(args.poses, 2)), axis=0)
            reposes = []
            for step in drag:
                targets = pixels.copy()
                targets[0] += step
                reposes.append(timed_post(client, path, {"handles": pixels.tolist(),
                                                         "targets": targets.tolist()}))
            body = {"handles": pixels.tolist(), "targets": targets.tolist()}
            pose = pose_request(json.dumps(body).encode(), session.size)
            rig = session.rig(pose)
            draws, cpu, encodes = [], [], []
            for _ in range(10):
                start, start_cpu = time.perf_counter(), time.process_time()
                frame = draw_posed(rig, pose.targets)
                draws.append(time.perf_counter() - start)
                cpu.append(time.process_time() - start_cpu)
                start = time.perf_counter()
                png_bytes(frame, FAST_PNG)
                encodes.append(time.perf_counter() - start)
        server.should_exit = True
        thread.join(timeout=30)
        store.close()
    print(f"re-pose of a drag ({args.handles} handles, weights cached), request to PNG over "
          f"HTTP: {summary(reposes)}")
    print(f"  of which drawing the last pose {np.median(draws):.3f} s and its PNG "
          f"{np.median(encodes):.3f} s (medians); the drawing's CPU time, all threads: "
          f"{np.median(cpu):.3f} s")
    print(f"  add a handle at {points} points: {summary(adding[2:])} from 3 handles on (the "
          "first solves with workers also start their forkserver)")
    print(f"load average of this machine: {' '.join(f'{x:.1f}' for x in os.getloadavg())} "
          f"({os.cpu_count()} cores)")
    print("What the browser waits for: during a drag each pointer move asks for a pose, with "
          "at most one request in flight per view (the latest pose waits, older ones are "
          "dropped), so it waits one re-pose per frame it shows; a click that adds a handle "
          "(or a right-click that removes one) waits for that handle set's BBW solve and one "
          "pose, after which the 3D view's weights and every drag of the set come from the "
          "cache.")


if __name__ == "__main__":
    main()
