"""`popout deform-image` as one function: lift the handles, solve the weights, move the mesh,
render it, inpaint what it leaves and composite, for every frame from rest to target.

The reconstruction's points carry the weights; the marching-cubes mesh is what is drawn, its
vertices weighted by the nearest points (`carry_weights`). Handle translations are linear in
time, so frame t of N moves every vertex by t / (N - 1) of its final displacement.

The work is split by how often it changes, so that `popout edit` re-poses without solving
again: per picture (`rest_pose`), per handle set (`rig_handles`) and per pose (`draw_pose`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from pipelines.evaluation.methods import WeightSolver
from pipelines.image.composite import composite, inpaint_background
from pipelines.image.image_io import Picture, with_alpha
from pipelines.image.pixel_handles import PixelHandles, handle_displacements, lift_handles
from pipelines.image.raster import Fragments, rasterize
from pipelines.image.render import HiddenColours, carry_weights, render_deformed

if TYPE_CHECKING:
    from pipelines.reconstruction.reconstruct import Reconstruction

# Stage names of `DeformedImage.seconds`, in order.
STAGES = ("laplacian", "bbw", "render", "inpaint")


@dataclass(frozen=True)
class DeformedImage:
    """The frames from rest to target (uint8 RGB, or RGBA for an RGBA input; the last is the
    result), the handles' point indices, the weights on the points and seconds per stage."""

    frames: list[np.ndarray]
    handles: np.ndarray
    weights: np.ndarray
    seconds: dict[str, float]


@dataclass(frozen=True)
class Rest:
    """What every pose of one picture shares: the rest mesh (vertices [m, 3], faces), what its
    pixels see (`fragments`), the inpainted background and the colours of hidden surfaces."""

    picture: Picture
    recon: Reconstruction
    vertices: np.ndarray
    faces: np.ndarray
    fragments: Fragments
    background: np.ndarray
    hidden_colours: HiddenColours


@dataclass(frozen=True)
class Rig:
    """One handle set on one rest pose: handle pixels [h, 2], their points [h] and depths [h],
    the weights on the points [n, h] and carried to the mesh vertices [m, h]. Any targets for
    these handles are drawn from it without solving again."""

    pixels: np.ndarray
    indices: np.ndarray
    depths: np.ndarray
    weights: np.ndarray
    vertex_weights: np.ndarray


def rest_pose(picture: Picture, recon: Reconstruction, hidden_colours: HiddenColours) -> Rest:
    """Rasterize the rest mesh and inpaint the background: the per-picture work of a pose."""
    vertices = np.asarray(recon.mesh.vertices, dtype=np.float64)
    faces = np.asarray(recon.mesh.faces, dtype=np.int64)
    return Rest(picture, recon, vertices, faces, rasterize(vertices, faces, recon.camera),
                inpaint_background(picture.rgb, picture.mask), hidden_colours)


def rig_handles(recon: Reconstruction, fragments: Fragments, handles: PixelHandles,
                solve: WeightSolver) -> Rig:
    """Lift the handle pixels to the reconstruction (rest-pose `fragments`) and solve their
    weights: the per-handle-set work of a pose."""
    indices, depths = lift_handles(handles, fragments, recon.camera, recon.points)
    weights = solve(indices)
    vertex_weights = carry_weights(recon.points, weights, np.asarray(recon.mesh.vertices))
    return Rig(handles.pixels, indices, depths, weights, vertex_weights)


def draw_pose(rest: Rest, rig: Rig, targets: np.ndarray, fraction: float = 1.0) -> np.ndarray:
    """The picture with its handles `fraction` of the way (0: rest, 1: target) to `targets`
    [h, 3] (u, v, dz): uint8 RGB, or RGBA (the deformed mask as alpha) for an RGBA input."""
    moved = handle_displacements(rig.pixels, targets, rig.depths, rest.recon.camera, fraction)
    render = render_deformed(rest.vertices, rest.vertices + rig.vertex_weights @ moved,
                             rest.faces, rest.recon.camera, rest.picture.rgb, rest.picture.mask,
                             rest.fragments, rest.hidden_colours)
    return with_alpha(composite(rest.background, render),
                      render.mask if rest.picture.has_alpha else None)


def deform_image(picture: Picture, recon: Reconstruction, handles: PixelHandles,
                 targets: np.ndarray, weight_solver: Callable[[Reconstruction], WeightSolver],
                 hidden_colours: HiddenColours, frames: int = 1,
                 done: Callable[[str], None] = lambda stage: None) -> DeformedImage:
    """Deform the object of `picture` so each handle pixel goes to its target (u, v, dz).

    `weight_solver` builds the operator for the reconstruction (timed as "laplacian") and
    returns handle indices -> weights on its points (timed as "bbw"). `frames` >= 1: the
    number of frames from the rest pose (t = 0, only when frames > 1) to the target (t = 1).
    `done` is told each stage as it ends ("laplacian", "bbw", "inpaint", then "frame" per
    frame), for a progress bar.
    """
    if frames < 1:
        raise ValueError("frames must be at least 1")
    clock = time.perf_counter()
    vertices = np.asarray(recon.mesh.vertices, dtype=np.float64)
    faces = np.asarray(recon.mesh.faces, dtype=np.int64)
    fragments = rasterize(vertices, faces, recon.camera)
    seconds = {"render": time.perf_counter() - clock}
    clock = time.perf_counter()
    solve = weight_solver(recon)
    seconds["laplacian"] = time.perf_counter() - clock
    done("laplacian")
    clock = time.perf_counter()
    rig = rig_handles(recon, fragments, handles, solve)
    seconds["bbw"] = time.perf_counter() - clock
    done("bbw")
    clock = time.perf_counter()
    background = inpaint_background(picture.rgb, picture.mask)
    seconds["inpaint"] = time.perf_counter() - clock
    done("inpaint")
    clock = time.perf_counter()
    rest = Rest(picture, recon, vertices, faces, fragments, background, hidden_colours)
    out = []
    for fraction in np.linspace(0.0, 1.0, frames) if frames > 1 else [1.0]:
        out.append(draw_pose(rest, rig, targets, fraction))
        done("frame")
    seconds["render"] += time.perf_counter() - clock
    return DeformedImage(out, rig.indices, rig.weights, {stage: seconds[stage] for stage in STAGES})
