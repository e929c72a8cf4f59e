"""`popout deform-image` as functions: lift the handles, solve the weights, move the input's
pixels and the hidden surface, inpaint what the object leaves and composite, for every frame
from rest to target.

The reconstruction's points carry the weights; the front sheet (one vertex per mask pixel) and
the hidden surface are what is drawn, their vertices weighted by the nearest points
(`carry_weights`). `prepare_pose` does everything that depends only on the reconstruction and
the handle set; `pose` draws one set of targets, so an interactive caller re-poses without
solving again. Handle translations are linear in time, so frame t of N moves every vertex by
t / (N - 1) of its final displacement.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from pipelines.evaluation.methods import WeightSolver
from pipelines.image.composite import composite, inpaint_background
from pipelines.image.front_sheet import FrontSheet, extend_depth, front_sheet
from pipelines.image.image_io import Picture
from pipelines.image.pixel_handles import PixelHandles, handle_displacements, lift_handles
from pipelines.image.render import ObjectRender, carry_weights
from pipelines.image.sheet_render import HiddenSurface, hidden_surface, render_sheet

if TYPE_CHECKING:
    from pipelines.reconstruction.reconstruct import Reconstruction

# Stage names of `DeformedImage.seconds`, in order.
STAGES = ("scene", "laplacian", "bbw", "render")


@dataclass(frozen=True)
class DeformedImage:
    """The frames from rest to target (uint8 RGB, or RGBA for an RGBA input; the last is the
    result), the handles' point indices, the weights on the points and seconds per stage."""

    frames: list[np.ndarray]
    handles: np.ndarray
    weights: np.ndarray
    seconds: dict[str, float]


@dataclass(frozen=True)
class Scene:
    """What the drawing needs of a picture and its reconstruction, before any handle: the
    front sheet, the hidden surface and the inpainted background."""

    picture: Picture
    recon: Reconstruction
    sheet: FrontSheet
    hidden: HiddenSurface
    background: np.ndarray


@dataclass(frozen=True)
class PosedHandles:
    """A scene with one handle set solved: the handles' pixels, point indices and depths, the
    weights on the points and carried to the sheet's and hidden surface's vertices."""

    scene: Scene
    pixels: np.ndarray
    indices: np.ndarray
    depths: np.ndarray
    weights: np.ndarray
    sheet_weights: np.ndarray
    hidden_weights: np.ndarray


def picture_alpha(picture: Picture) -> np.ndarray:
    """Coverage in [0, 1] of the object: the alpha channel where the mask is the alpha, else
    the (binary) mask."""
    if picture.has_alpha and not picture.mask_given:
        return picture.image[..., 3] / 255.0
    return picture.mask.astype(np.float64)


def prepare_scene(picture: Picture, recon: Reconstruction) -> Scene:
    """The sheet, hidden surface and background of a picture's reconstruction; the sheet has
    every pixel of some coverage (the anti-aliased edge too), at the nearest mask pixel's
    depth where it is off the mask."""
    alpha = picture_alpha(picture)
    sheet = front_sheet(extend_depth(recon.front_depth, alpha > 0), recon.camera, picture.rgb,
                        alpha)
    vertices = np.asarray(recon.mesh.vertices, dtype=np.float64)
    hidden = hidden_surface(vertices, np.asarray(recon.mesh.faces, dtype=np.int64),
                            recon.camera, recon.surface_colours(vertices), alpha > 0)
    return Scene(picture, recon, sheet, hidden, inpaint_background(picture.rgb, picture.mask))


def prepare_pose(scene: Scene, handles: PixelHandles, solve: WeightSolver) -> PosedHandles:
    """Lift the handles, solve their weights and carry them to what is drawn."""
    recon = scene.recon
    indices, depths = lift_handles(handles, recon.front_depth, recon.camera, recon.points)
    weights = solve(indices)
    return PosedHandles(scene, handles.pixels, indices, depths, weights,
                        carry_weights(recon.points, weights, scene.sheet.vertices),
                        carry_weights(recon.points, weights, scene.hidden.vertices))


def draw(scene: Scene, sheet_weights: np.ndarray, hidden_weights: np.ndarray,
         moved: np.ndarray) -> ObjectRender:
    """The object alone with its handles displaced by `moved` (h, 3), world frame."""
    return render_sheet(scene.sheet, scene.sheet.vertices + sheet_weights @ moved,
                        scene.hidden, scene.hidden.vertices + hidden_weights @ moved,
                        scene.recon.camera)


def pose(posed: PosedHandles, targets: np.ndarray, fraction: float = 1.0) -> np.ndarray:
    """The picture with each handle moved `fraction` of the way to its target (u, v, dz):
    uint8 RGB, or RGBA whose alpha is the moved object's for an RGBA input."""
    scene = posed.scene
    moved = handle_displacements(posed.pixels, targets, posed.depths, scene.recon.camera,
                                 fraction)
    render = draw(scene, posed.sheet_weights, posed.hidden_weights, moved)
    rgba = scene.picture.has_alpha
    rgb = composite(scene.background, render, blend=not rgba)
    if not rgba:
        return rgb
    return np.dstack([rgb, np.round(render.alpha * 255.0).astype(np.uint8)])


def deform_image(picture: Picture, recon: Reconstruction, handles: PixelHandles,
                 targets: np.ndarray, weight_solver: Callable[[Reconstruction], WeightSolver],
                 frames: int = 1,
                 done: Callable[[str], None] = lambda stage: None) -> DeformedImage:
    """Deform the object of `picture` so each handle pixel goes to its target (u, v, dz).

    `weight_solver` builds the operator for the reconstruction (timed as "laplacian") and
    returns handle indices -> weights on its points (timed as "bbw"). `frames` >= 1: the
    number of frames from the rest pose (t = 0, only when frames > 1) to the target (t = 1).
    `done` is told each stage as it ends ("scene": the sheet, hidden surface and inpainted
    background; "laplacian", "bbw", then "frame" per frame), for a progress bar.
    """
    if frames < 1:
        raise ValueError("frames must be at least 1")
    seconds = {}
    clock = time.perf_counter()
    scene = prepare_scene(picture, recon)
    seconds["scene"] = time.perf_counter() - clock
    done("scene")
    clock = time.perf_counter()
    solve = weight_solver(recon)
    seconds["laplacian"] = time.perf_counter() - clock
    done("laplacian")
    clock = time.perf_counter()
    posed = prepare_pose(scene, handles, solve)
    seconds["bbw"] = time.perf_counter() - clock
    done("bbw")
    clock = time.perf_counter()
    out = []
    for fraction in np.linspace(0.0, 1.0, frames) if frames > 1 else [1.0]:
        out.append(pose(posed, targets, float(fraction)))
        done("frame")
    seconds["render"] = time.perf_counter() - clock
    return DeformedImage(out, posed.indices, posed.weights,
                         {stage: seconds[stage] for stage in STAGES})
