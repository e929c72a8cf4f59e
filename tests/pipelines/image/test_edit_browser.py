"""`popout edit` in a real browser: Debian's Chromium driven by Playwright, against the real
command (shipped models, real reconstruction) on 127.0.0.1. Upload a render, wait for "ready",
add two handles, drag one, check the canvas changed near it and not far from it, look at the
3D view, export, and reproduce the export with `popout deform-image`; stopping the server
removes its uploads."""

from __future__ import annotations

import io
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from pipelines.image.image_io import Picture
from tests.conftest import REPO
from tests.fixtures.meshes import capsule_union
from tests.fixtures.scenes import render, side_camera
from tests.pipelines.image.conftest import AXIS, albedo

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
pytestmark = pytest.mark.skipif(
    not Path(CHROMIUM).is_file(),
    reason="Debian's chromium is not installed (`apt-get install chromium`; `make system` "
    "and .ci/run install it)")
# What the test asks of Chromium: no sandbox (root in a container), WebGL on the CPU through
# SwiftShader, and none of the background traffic a closed network refuses.
FLAGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--no-first-run", "--disable-quic"]
# The render's size, and the reconstruction settings of both the server and deform-image
# (small, so that the test takes about a minute).
SIZE = 128
SETTINGS = ["--resolution", "64", "--tet-quality", "fast", "--bbw-workers", "1"]
DRAG_PX = 30


@dataclass(frozen=True)
class Server:
    url: str
    process: subprocess.Popen
    uploads: Path
    image: Path
    tet_cache: Path


def _popout(*args: str) -> list[str]:
    return [sys.executable, "-m", "pipelines.cli", *args]


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(REPO), "PYOPENGL_PLATFORM":
            os.environ.get("PYOPENGL_PLATFORM", "egl")}


def _start(folder: Path, image: Path, given: bool = False) -> Server:
    """`popout edit --port 0` with the shipped models, its fTetWild meshes in `folder` (with
    `given`, `image` is the command's IMAGE, which the page opens by itself)."""
    tet_cache = folder / "tets"
    process = subprocess.Popen(_popout("edit", *([str(image)] if given else []), "--port", "0",
                                       "--tet-cache", str(tet_cache), *SETTINGS),
                               cwd=REPO, env=_env(),
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    line = process.stdout.readline()
    found = re.search(r"open (http://127\.0\.0\.1:\d+/) \(uploads in (\S+),", line)
    if found is None:
        process.kill()
        raise AssertionError(f"popout edit printed {line!r}{process.stdout.read()}")
    return Server(found[1], process, Path(found[2]), image, tet_cache)


@pytest.fixture(scope="module")
def picture(tmp_path_factory: pytest.TempPathFactory) -> Picture:
    """The capsule cross rendered at SIZE x SIZE (RGBA: its alpha is the object)."""
    mesh = capsule_union()
    return render(mesh.vertices, mesh.faces, albedo(mesh.vertices),
                  side_camera(mesh, SIZE, AXIS))


@pytest.fixture(scope="module")
def server(picture: Picture, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """The server, and the RGBA render it will edit."""
    folder = tmp_path_factory.mktemp("browser")
    image = folder / "cross.png"
    Image.fromarray(picture.image).save(image)
    server = _start(folder, image)
    yield server
    if server.process.poll() is None:
        server.process.kill()


@pytest.fixture(scope="module")
def browser(tmp_path_factory: pytest.TempPathFactory) -> Iterator:
    """Chromium with a fresh profile."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        context = playwright.chromium.launch_persistent_context(
            str(tmp_path_factory.mktemp("profile")), executable_path=CHROMIUM, headless=True,
            args=FLAGS, accept_downloads=True, viewport={"width": 1400, "height": 1000})
        yield context
        context.close()


@pytest.fixture(scope="module")
def page(server: Server, browser) -> Iterator:  # noqa: ANN001 (a Playwright context)
    """A page on the server's URL."""
    page = browser.new_page()
    page.goto(server.url)
    yield page
    page.close()


def _canvas(page, source: str = "learned") -> np.ndarray:  # noqa: ANN001 (a Playwright page)
    """The RGBA pixels of a view's image canvas."""
    data = page.evaluate("""(source) => {
        const canvas = document.querySelector(`.view[data-source="${source}"] canvas.image`);
        const pixels = canvas.getContext("2d").getImageData(0, 0, canvas.width, canvas.height);
        return {width: canvas.width, height: canvas.height, data: Array.from(pixels.data)};
    }""", source)
    return np.array(data["data"], dtype=np.uint8).reshape(data["height"], data["width"], 4)


def _settled(page, handles: int, timeout: float = 300.0) -> dict:  # noqa: ANN001
    """Wait until the learned view shows a pose of `handles` handles with nothing pending (a
    new handle set solves BBW, and the first solve starts its worker processes: on a loaded
    2-core machine that took over a minute)."""
    selector = '.view[data-source="learned"] canvas.image'
    page.wait_for_function(f"""() => {{
        const canvas = document.querySelector('{selector}');
        return canvas && canvas.dataset.pending === "0" && canvas.dataset.shown
            && JSON.parse(canvas.dataset.shown).handles.length === {handles};
    }}""", timeout=timeout * 1000)
    return json.loads(page.get_attribute(selector, "data-shown"))


def _screen(page, u: float, v: float) -> tuple[float, float]:  # noqa: ANN001
    """Page coordinates of image pixel (u, v) in the learned view."""
    box = page.locator('.view[data-source="learned"] canvas.overlay').bounding_box()
    return (box["x"] + (u + 0.5) * box["width"] / SIZE,
            box["y"] + (v + 0.5) * box["height"] / SIZE)


def _download(page, button: str, folder: Path) -> Path:  # noqa: ANN001
    with page.expect_download() as info:
        page.click(button)
    path = folder / info.value.suggested_filename
    info.value.save_as(path)
    return path


def test_edit_an_image_in_the_browser(server: Server, page, tmp_path: Path) -> None:  # noqa: ANN001
    assert page.evaluate("() => !!document.createElement('canvas').getContext('webgl2')")
    page.set_input_files("#file", str(server.image))
    page.wait_for_selector('body[data-state="ready"], body[data-state="failed"]',
                           timeout=600_000)
    assert page.get_attribute("body", "data-state") == "ready", page.text_content("#status")
    mask = np.asarray(Image.open(server.image))[..., 3] > 127
    rows, columns = np.nonzero(mask)
    centre = (int(np.median(columns)), int(np.median(rows)))
    top = (centre[0], int(rows.min()) + 14)
    for u, v in (top, centre):
        page.mouse.click(*_screen(page, u, v))
    assert _settled(page, 2)["handles"] == [list(top), list(centre)]
    before = _canvas(page)
    x, y = _screen(page, *top)
    page.mouse.move(x, y)
    page.mouse.down()
    for step in range(1, 7):
        page.mouse.move(x + DRAG_PX * step / 6, y)
    page.mouse.up()
    pose = _settled(page, 2)
    moved = DRAG_PX * SIZE / page.locator(".view canvas.overlay").bounding_box()["width"]
    assert abs(pose["targets"][0][0] - (top[0] + moved)) < 0.6
    after = _canvas(page)
    change = np.abs(after.astype(int) - before.astype(int)).max(axis=2) > 24
    v_grid, u_grid = np.mgrid[:SIZE, :SIZE]
    distance = np.hypot(u_grid - top[0], v_grid - top[1])
    assert change[distance < 12].mean() > 0.1
    # Measured 1.0% of the far pixels: with two handles the weights are smooth, and the input's
    # own pixels (the front sheet) move wherever the top handle's weight is not zero.
    assert change[distance > 45].mean() < 0.03

    page.check("#show-3d")
    page.wait_for_function("() => document.querySelector('#view3d canvas').width > 0")
    time.sleep(1.0)
    shot = np.asarray(Image.open(io.BytesIO(
        page.locator("#view3d canvas").screenshot())).convert("RGB")).astype(int)
    assert (np.abs(shot - shot[0, 0]).max(axis=2) > 30).mean() > 0.01
    assert "3D view:" not in page.text_content("#status")

    exported = {name: _download(page, f"#export-{name}", tmp_path)
                for name in ("png", "gif", "handles", "targets")}
    assert exported["handles"].read_text() == f"{top[0]} {top[1]}\n{centre[0]} {centre[1]}\n"
    with Image.open(exported["gif"]) as motion:
        assert motion.n_frames > 1
    ours = np.asarray(Image.open(exported["png"]))
    assert ours.shape == (SIZE, SIZE, 4)
    again = tmp_path / "again.png"
    done = subprocess.run(_popout("deform-image", str(server.image), "--handles",
                                  str(exported["handles"]), "--targets",
                                  str(exported["targets"]), "--out", str(again), "--tet-cache",
                                  str(server.tet_cache), *SETTINGS),
                          cwd=REPO, env=_env(), capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    assert np.array_equal(np.asarray(Image.open(again)), ours)


def test_an_image_without_alpha_gets_a_mask_to_correct(picture: Picture, browser,  # noqa: ANN001
                                                        tmp_path: Path) -> None:
    """The RGB render on a grey background, given on the command line: GrabCut's mask is
    proposed, the brush paints it, and "reconstruct" uploads the image with the corrected
    mask."""
    rgb = np.where(picture.mask[..., None], picture.rgb, 128).astype(np.uint8)
    image = tmp_path / "photo.png"
    Image.fromarray(rgb).save(image)
    server = _start(tmp_path, image, given=True)
    try:
        page = browser.new_page()
        page.goto(server.url)
        page.wait_for_selector('body[data-state="masking"] #mask-step:not([hidden])',
                               timeout=60_000)
        proposed = _mask_canvas(page)
        box = page.locator("#mask-canvas").bounding_box()
        page.mouse.move(box["x"] + 4, box["y"] + 4)
        page.mouse.down()
        page.mouse.move(box["x"] + 40, box["y"] + 4, steps=5)
        page.mouse.up()
        painted = _mask_canvas(page)
        assert np.abs(painted.astype(int) - proposed.astype(int)).max(axis=2)[:8, :8].any()
        page.click("#mask-accept")
        page.wait_for_selector('body[data-state="reconstructing"] #progress:not([hidden])',
                               timeout=60_000)
        stored = next(server.uploads.glob("uploads/*/mask"))
        mask = np.asarray(Image.open(stored).convert("L")) > 127
        truth = picture.mask
        assert mask[:2, :8].all() and (mask & truth).sum() / truth.sum() > 0.9
        page.close()
    finally:
        server.process.send_signal(signal.SIGTERM)
        assert server.process.wait(timeout=60) == 0


def _mask_canvas(page) -> np.ndarray:  # noqa: ANN001
    """The mask step's canvas (image with the red mask tint), RGB."""
    data = page.evaluate("""() => {
        const canvas = document.getElementById("mask-canvas");
        const pixels = canvas.getContext("2d").getImageData(0, 0, canvas.width, canvas.height);
        return {width: canvas.width, height: canvas.height, data: Array.from(pixels.data)};
    }""")
    return np.array(data["data"], np.uint8).reshape(data["height"], data["width"], 4)[..., :3]


def test_stopping_the_server_removes_its_uploads(server: Server) -> None:
    assert server.uploads.is_dir() and any(server.uploads.iterdir())
    server.process.send_signal(signal.SIGTERM)
    assert server.process.wait(timeout=60) == 0
    assert not server.uploads.exists()
