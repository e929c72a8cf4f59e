"""`popout deform-image` as one function: lift the handles, solve the weights, move the mesh,
render it, inpaint what it leaves and composite, for every frame from rest to target.

The reconstruction's points carry the weights; the marching-cubes mesh is what is drawn, its
vertices weighted by the nearest points (`carry_weights`). Handle translations are linear in
time, so frame t of N moves every vertex by t / (N - 1) of its final displacement.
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
from pipelines.image.raster import rasterize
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
    rest = np.asarray(recon.mesh.vertices, dtype=np.float64)
    faces = np.asarray(recon.mesh.faces, dtype=np.int64)
    rest_fragments = rasterize(rest, faces, recon.camera)
    indices, depths = lift_handles(handles, rest_fragments, recon.camera, recon.points)
    seconds = {"render": time.perf_counter() - clock}
    clock = time.perf_counter()
    solve = weight_solver(recon)
    seconds["laplacian"] = time.perf_counter() - clock
    done("laplacian")
    clock = time.perf_counter()
    weights = solve(indices)
    seconds["bbw"] = time.perf_counter() - clock
    done("bbw")
    clock = time.perf_counter()
    background = inpaint_background(picture.rgb, picture.mask)
    seconds["inpaint"] = time.perf_counter() - clock
    done("inpaint")
    clock = time.perf_counter()
    vertex_weights = carry_weights(recon.points, weights, rest)
    out = []
    for fraction in np.linspace(0.0, 1.0, frames) if frames > 1 else [1.0]:
        moved = handle_displacements(handles.pixels, targets, depths, recon.camera, fraction)
        render = render_deformed(rest, rest + vertex_weights @ moved, faces, recon.camera,
                                 picture.rgb, picture.mask, rest_fragments, hidden_colours)
        out.append(with_alpha(composite(background, render),
                              render.mask if picture.has_alpha else None))
        done("frame")
    seconds["render"] += time.perf_counter() - clock
    return DeformedImage(out, indices, weights, {stage: seconds[stage] for stage in STAGES})
