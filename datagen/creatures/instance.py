"""One instance of a family: its drawn parameters, its rest mesh, and its poses.

Randomness
    Instance i of family f draws its parameters from
    ``schemas.conventions.keyed_rng(seed, f, "instance-iiii")`` and pose p from
    ``keyed_rng(seed, f, "instance-iiii", "pose-pp")``: an instance depends only on (seed, f,
    i), never on which other families or how many instances a run makes.
Pose checks
    Every pose is checked (`datagen.creatures.checks`); a pose whose buried share exceeds
    MAX_BURIED is redrawn from the same generator with the next of ATTEMPTS (a smaller share of
    the free ranges, then no contact sweep); when none passes, the instance fails.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from datagen.creatures.checks import SolidReport, check_solid
from datagen.creatures.params import draw_params
from datagen.creatures.posing import PoseDraw, contact_gaps, draw_pose, posed
from datagen.creatures.registry import Family
from datagen.creatures.rest import RestMesh, rest_mesh
from schemas.conventions import keyed_rng

MAX_BURIED = 0.02
# (share of the free ranges, contact poses allowed) of each successive draw of a pose.
ATTEMPTS = ((1.0, True), (0.5, True), (0.25, True), (0.5, False), (0.25, False))


@dataclass(frozen=True, eq=False)
class PosedMesh:
    """One pose of an instance: vertices (the rest mesh's faces), draw, checks and gaps."""

    vertices: np.ndarray
    draw: PoseDraw
    report: SolidReport
    gaps: dict[str, float]


@dataclass(frozen=True, eq=False)
class Instance:
    """An instance's parameters, rest mesh and poses (pose 0 is the rest pose)."""

    family: str
    index: int
    params: Any
    rest: RestMesh
    poses: list[PosedMesh]

    @property
    def subject(self) -> str:
        """The instance's id, unique across families: ``<family>-<index>``."""
        return f"{self.family}-{self.index:04d}"


def instance_key(index: int) -> str:
    """The seeding key of instance `index`."""
    return f"instance-{index:04d}"


def make_instance(family: Family, index: int, poses: int, seed: int) -> Instance:
    """Draw, mesh and pose instance `index` of `family`; ValueError when it is not one solid."""
    params = draw_params(family.params, keyed_rng(seed, family.name, instance_key(index)))
    body = family.build(params)
    rest = rest_mesh(body, family.edge, family.blend)
    result = []
    for p in range(poses):
        rng = keyed_rng(seed, family.name, instance_key(index), f"pose-{p:02d}")
        for scale, contacts in ATTEMPTS:
            draw = draw_pose(body, rest, rng, p, family.contact_share if contacts else 0.0,
                             scale)
            vertices = posed(body, rest, draw.angles)
            report = check_solid(vertices, rest.faces)
            if report.buried_fraction <= MAX_BURIED:
                break
        else:
            raise ValueError(f"pose {p}: {report.buried_fraction:.1%} of the surface is buried "
                             f"inside the solid in every draw (over {MAX_BURIED:.0%})")
        if not report.ok:
            raise ValueError(f"pose {p} is not one closed solid (watertight {report.watertight}, "
                             f"{report.bodies} bodies, volume {report.volume:.3g})")
        result.append(PosedMesh(vertices, draw, report, contact_gaps(body, rest, vertices)))
    return Instance(family.name, index, params, rest, result)

