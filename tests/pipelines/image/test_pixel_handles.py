"""Pixel handles and targets: reading them with one-line errors, lifting them to the front-most
surface, and the displacements their targets ask for."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage

from pipelines.deform.handle_files import HandleFileError
from pipelines.image.pixel_handles import (
    PixelHandles,
    handle_displacements,
    lift_handles,
    read_pixel_handles,
    read_pixel_targets,
)
from tests.pipelines.image.conftest import Scene


def _write(path: Path, rows: np.ndarray, header: str = "") -> Path:
    path.write_text(header + "".join(" ".join(f"{x:g}" for x in row) + "\n" for row in rows))
    return path


def test_a_pixel_off_the_object_names_its_line(scene: Scene, tmp_path: Path) -> None:
    pixels = scene.pixels()
    good = _write(tmp_path / "good.txt", pixels, "# u v\n\n")
    assert np.array_equal(read_pixel_handles(good, scene.picture.mask).lines,
                          np.arange(3, 3 + len(pixels)))
    off = pixels.copy()
    off[1] = [2, 2]
    with pytest.raises(HandleFileError, match=r"line 4: pixel \(2, 2\) is off the object"):
        read_pixel_handles(_write(tmp_path / "off.txt", off, "# u v\n\n"), scene.picture.mask)
    with pytest.raises(HandleFileError, match="line 1: pixel .* is off the object"):
        read_pixel_handles(_write(tmp_path / "out.txt", [[500, 40]]), scene.picture.mask)
    with pytest.raises(HandleFileError, match="each line must be a pixel 'u v'"):
        read_pixel_handles(_write(tmp_path / "xyz.txt", [[40, 40, 1]]), scene.picture.mask)


def test_targets_need_one_line_per_handle(tmp_path: Path) -> None:
    both = _write(tmp_path / "t.txt", [[1, 2]]).read_text() + "3 4 5\n"
    (tmp_path / "t.txt").write_text(both)
    assert np.array_equal(read_pixel_targets(tmp_path / "t.txt", 2), [[1, 2, 0], [3, 4, 5]])
    with pytest.raises(HandleFileError, match="has 2 lines but there are 3 handles"):
        read_pixel_targets(tmp_path / "t.txt", 3)
    with pytest.raises(HandleFileError, match="line 1: expected 'u v' or 'u v dz'"):
        read_pixel_targets(_write(tmp_path / "w.txt", [[1, 2, 3, 4]]), 1)


def test_handles_lift_to_the_front_surface(scene: Scene, tmp_path: Path) -> None:
    recon = scene.recon
    handles = read_pixel_handles(_write(tmp_path / "h.txt", scene.pixels()), recon.mask)
    indices, depths = lift_handles(handles, recon.front_depth, recon.camera, recon.points)
    # Every handle sits on the front of the cross (x = 0.3), not on its back (x = -0.3).
    assert np.allclose(depths, recon.camera.distance - 0.3, atol=0.02)
    assert np.abs(recon.points[indices] - scene.handle_points).max() < 0.1
    twice = _write(tmp_path / "twice.txt", scene.pixels()[[0, 1, 0]])
    with pytest.raises(HandleFileError, match="lines 1 and 3 give the same pixel"):
        read_pixel_handles(twice, recon.mask)
    # Neighbouring pixels get distinct points even where they share the nearest one.
    close = read_pixel_handles(_write(tmp_path / "close.txt", scene.pixels()[[4, 4]] + [[0, 0],
                                                                                    [1, 0]]),
                               recon.mask)
    indices, _ = lift_handles(close, recon.front_depth, recon.camera, recon.points)
    assert indices[0] != indices[1]


def test_targets_move_by_pixels_in_the_image_plane_and_in_depth(scene: Scene) -> None:
    camera = scene.recon.camera
    pixels = scene.pixels()[:2]
    depths = np.full(2, camera.distance)
    targets = np.c_[pixels + [[3, 0], [0, -2]], [0, 4]]
    moved = handle_displacements(pixels, targets, depths, camera) @ camera.rotation.T
    assert np.allclose(moved * camera.K[0, 0], [[3, 0, 0], [0, -2, 4]])
    assert np.allclose(handle_displacements(pixels, targets, depths, camera, 0.5),
                       0.5 * handle_displacements(pixels, targets, depths, camera))
    assert np.array_equal(handle_displacements(pixels, np.c_[pixels, [0, 0]], depths, camera),
                          np.zeros((2, 3)))


def test_every_pixel_of_the_masks_one_pixel_border_is_a_handle(scene: Scene,
                                                               tmp_path: Path) -> None:
    """The border pixels (on the mask, a 4-neighbour off it) lift to finite depths even where
    the mesh's own silhouette misses their centres."""
    recon = scene.recon
    mask = recon.mask
    inner = ndimage.binary_erosion(mask)
    rows, columns = np.nonzero(mask & ~inner)
    border = np.column_stack([columns, rows])
    handles = read_pixel_handles(_write(tmp_path / "border.txt", border), mask)
    # One handle per point at most: lift the border in slices of a few hundred pixels.
    for start in range(0, len(border), 200):
        part = handles.pixels[start:start + 200]
        chunk = PixelHandles(handles.path, part, handles.lines[start:start + 200])
        _, depths = lift_handles(chunk, recon.front_depth, recon.camera, recon.points)
        assert np.isfinite(depths).all()
    assert len(border) > 100


def test_a_pixel_off_the_object_is_a_one_line_error_when_lifting(scene: Scene,
                                                                 tmp_path: Path) -> None:
    recon = scene.recon
    everywhere = np.ones_like(recon.mask)
    handles = read_pixel_handles(_write(tmp_path / "h.txt", [[48, 20], [3, 3]]), everywhere)
    with pytest.raises(HandleFileError, match=r"line 2: pixel \(3, 3\) is off the object"):
        lift_handles(handles, recon.front_depth, recon.camera, recon.points)
