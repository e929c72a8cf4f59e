"""The registry of shape families (`datagen.creatures.families`, one module each).

`FAMILIES` maps a family's name to its `Family`. Which families are held out of training as
a whole is a split convention, `schemas.conventions.UNSEEN_FAMILIES`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from datagen.creatures.body import Body
from datagen.creatures.families import (
    capsules,
    cartoons,
    multipeds,
    quadrupeds,
    robots,
    serpents,
    tailed_bipeds,
    tentacled,
    winged,
)


@dataclass(frozen=True)
class Family:
    """A family: its parameter dataclass, how a body is built from drawn parameters, the
    meshing edge length and skinning blend width (metres), and the share of contact poses."""

    name: str
    params: type
    build: Callable[[Any], Body]
    summary: str
    edge: float = 0.035
    blend: float = 0.015
    contact_share: float = 0.7


FAMILIES: dict[str, Family] = {f.name: f for f in (
    Family("quadrupeds", quadrupeds.QuadrupedParams, quadrupeds.build,
           "four two-segment legs, neck, head, tail"),
    Family("tailed_bipeds", tailed_bipeds.TailedBipedParams, tailed_bipeds.build,
           "upright torso on two legs, two arms, a long tail"),
    Family("multipeds", multipeds.MultipedParams, multipeds.build,
           "a segmented trunk with 3-6 leg pairs and 0-3 arm pairs"),
    Family("serpents", serpents.SerpentParams, serpents.build,
           "one long tapered chain of 10-16 segments that coils onto itself"),
    Family("tentacled", tentacled.TentacledParams, tentacled.build,
           "a round mantle with 4-8 long tapered tentacles"),
    Family("winged", winged.WingedParams, winged.build,
           "a torso with flat wings, a flat tail fin and flat ears"),
    Family("robots", robots.RobotParams, robots.build,
           "hard-edged boxes: torso, head, two-segment arms and legs, antenna", blend=0.01),
    Family("cartoons", cartoons.CartoonParams, cartoons.build,
           "a head as large as the body, stubby arms and legs, ears"),
    Family("capsules", capsules.CapsuleParams, capsules.build,
           "the original zero-shot creatures: 2-6 capsule limbs in random directions, often a "
           "twin pair a few centimetres apart"),
)}
