"""`popout deform-image`: one-line errors for what a user can get wrong, and the files it
writes. The motion tests swap only `reconstruct` for the ground-truth reconstruction (an
untrained reconstructor's surface is an arbitrary blob); checkpoints, texture, weights,
rendering and files are the real ones. One test runs a fresh reconstructor itself."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from scipy import ndimage

import pipelines.image.cli as image_cli
from pipelines.cli import main as popout
from pipelines.image.raster import rasterize
from pipelines.reconstruction.reconstruct import load_reconstructor, reconstruct
from tests.pipelines.image.conftest import Scene


@pytest.fixture()
def files(scene: Scene, tmp_path: Path) -> dict[str, Path]:
    """The scene's picture (RGBA and RGB), handles at its arm tips, targets 4 pixels right."""
    paths = {name: tmp_path / name for name in
             ("image.png", "rgb.png", "handles.txt", "targets.txt", "out.png")}
    Image.fromarray(scene.picture.image).save(paths["image.png"])
    Image.fromarray(scene.picture.rgb).save(paths["rgb.png"])
    pixels = scene.pixels()
    paths["handles.txt"].write_text("".join(f"{u:g} {v:g}\n" for u, v in pixels))
    paths["targets.txt"].write_text("".join(f"{u + 4:g} {v:g}\n" for u, v in pixels))
    return paths


def _args(files: dict[str, Path], *extra: str, image: str = "image.png") -> list[str]:
    return ["deform-image", str(files[image]), "--handles", str(files["handles.txt"]),
            "--targets", str(files["targets.txt"]), "--out", str(files["out.png"]),
            "--bbw-workers", "1", *extra]


def test_user_errors_are_one_line(files: dict[str, Path], tmp_path: Path,
                                  laplacian_checkpoint: Path, recon_checkpoint: Path,
                                  capsys: pytest.CaptureFixture[str]) -> None:
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(np.random.default_rng(0).bytes(512))
    (tmp_path / "off.txt").write_text("# off the object on line 2\n2 2\n")
    (tmp_path / "short.txt").write_text("40 40\n")
    models = ["--recon", str(recon_checkpoint), "--checkpoint", str(laplacian_checkpoint)]
    cases = [
        (_args(files, *models, image="rgb.png"), "has no alpha channel; give the object's mask"),
        (_args(files, *models, "--frames", "0"), "--frames must be at least 1"),
        (_args(files, *models, "--pin", "0"), "--pin must be at least 1"),
        (_args(files, *models) + ["--targets", str(tmp_path / "short.txt")],
         "has 1 lines but there are 5 handles"),
        (_args(files, *models) + ["--handles", str(tmp_path / "off.txt"),
                                  "--targets", str(tmp_path / "short.txt")],
         "line 2: pixel (2, 2) is off the object"),
        (_args(files, "--recon", str(recon_checkpoint), "--checkpoint", str(corrupt)),
         "is not a readable Laplacian-network checkpoint"),
        (_args(files, "--recon", str(corrupt), "--checkpoint", str(laplacian_checkpoint)),
         "is not a readable reconstructor checkpoint"),
        (_args(files, "--recon", str(tmp_path / "none.pt")),
         "does not exist; train one with `train recon"),
        (_args(files, "--recon", str(recon_checkpoint), "--checkpoint",
               str(tmp_path / "none.pt")), "does not exist; train one with `train --shards"),
    ]
    for args, message in cases:
        assert popout(args) == 2
        error = capsys.readouterr().err
        assert error.startswith("error: ") and message in error and error.count("\n") == 1, error
    assert not files["out.png"].exists()


@pytest.mark.parametrize("rgb_with_mask", [False, True])
def test_writes_the_image_and_the_motion(files: dict[str, Path], scene: Scene,
                                         laplacian_checkpoint: Path, recon_checkpoint: Path,
                                         monkeypatch: pytest.MonkeyPatch,
                                         rgb_with_mask: bool) -> None:
    monkeypatch.setattr(image_cli, "reconstruct", lambda *args, **kwargs: scene.recon)
    gif = files["out.png"].with_suffix(".gif")
    extra = ["--recon", str(recon_checkpoint), "--checkpoint", str(laplacian_checkpoint),
             "--gif", str(gif), "--frames", "4"]
    if rgb_with_mask:
        mask = files["out.png"].with_name("mask.png")
        Image.fromarray(scene.picture.mask).save(mask)
        extra += ["--mask", str(mask)]
    assert popout(_args(files, *extra, image="rgb.png" if rgb_with_mask else "image.png")) == 0
    out = np.asarray(Image.open(files["out.png"]))
    assert out.shape[2] == (3 if rgb_with_mask else 4)
    if not rgb_with_mask:
        # The alpha moves with the object, its anti-aliased edge included.
        moved = np.roll(scene.picture.image[..., 3], 4, axis=1)
        assert (np.abs(out[..., 3].astype(int) - moved) <= 1).mean() > 0.995
    with Image.open(gif) as motion:
        assert motion.n_frames == 4


def test_the_real_reconstructor_path(files: dict[str, Path], scene: Scene,
                                     laplacian_checkpoint: Path, recon_checkpoint: Path) -> None:
    """Nothing swapped: the fresh reconstructor's surface is an arbitrary blob, so the handles
    are two pixels that it covers on the object (found by reconstructing once here: the blob
    depends only on the checkpoint and the image)."""
    recon = reconstruct(scene.picture.image, None, load_reconstructor(recon_checkpoint),
                        resolution=16)
    covered = rasterize(recon.mesh.vertices, recon.mesh.faces, recon.camera).mask
    rows, columns = np.nonzero(ndimage.binary_erosion(covered & scene.picture.mask,
                                                      iterations=2))
    if len(rows) < 2:
        pytest.skip("the fresh reconstructor's surface misses the object")
    pick = [0, len(rows) - 1]
    files["handles.txt"].write_text("".join(f"{columns[k]} {rows[k]}\n" for k in pick))
    files["targets.txt"].write_text("".join(f"{columns[k] + 2} {rows[k] - 2}\n" for k in pick))
    gif = files["out.png"].with_suffix(".gif")
    models = ["--recon", str(recon_checkpoint), "--checkpoint", str(laplacian_checkpoint),
              "--resolution", "16"]
    assert popout(_args(files, *models, "--gif", str(gif), "--frames", "3")) == 0
    assert np.asarray(Image.open(files["out.png"])).shape == (*scene.picture.mask.shape, 4)
    with Image.open(gif) as motion:
        assert motion.n_frames == 3
