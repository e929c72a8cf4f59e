"""Big-headed cartoon figures: a head about as large as the body, a round body, stubby arms and
legs, flattened round ears and a nose.

Z up, facing -Y, metres. Contacts: either arm raised onto the head or brought in against the
body, one leg pressed onto the other.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datagen.creatures.body import Body, BodyBuilder
from datagen.creatures.families.tailed_bipeds import add_arms, add_legs
from datagen.creatures.params import span
from datagen.creatures.shapes import ellipsoid, sphere

LEG_GAP = 0.05


@dataclass(frozen=True)
class CartoonParams:
    """Drawn proportions (metres) of one cartoon figure."""

    leg_length: float = span(0.12, 0.3)
    leg_radius: float = span(0.04, 0.07)
    body_radius: float = span(0.12, 0.22)
    body_height: float = span(1.0, 1.5)
    head_ratio: float = span(1.1, 1.8)
    head_squash: float = span(0.8, 1.1)
    arm_length: float = span(0.15, 0.35)
    arm_radius: float = span(0.03, 0.06)
    ear_size: float = span(0.3, 0.6)
    ear_angle: float = span(10.0, 45.0)
    nose: float = span(0.08, 0.2)


def build(p: CartoonParams) -> Body:
    """The body of one cartoon figure."""
    b = BodyBuilder()
    hip_z = p.leg_length + p.leg_radius
    center = np.array([0.0, 0.0, hip_z + p.body_radius * p.body_height * 0.7])
    b.bone("body", None, center)
    b.part("body", ellipsoid(center, (p.body_radius, p.body_radius * 0.9,
                                      p.body_radius * p.body_height)))
    add_legs(b, "body", hip_z + p.leg_radius, p.leg_radius * 1.3 + LEG_GAP / 2,
             p.leg_length + p.leg_radius, p.leg_radius)
    top = center[2] + p.body_radius * p.body_height
    head_r = p.body_radius * p.head_ratio * 1.2
    add_arms(b, "body", top - p.body_radius * 0.4, p.body_radius * 0.9, p.arm_length,
             p.arm_radius, ("body",))
    neck = np.array([0.0, 0.0, top - p.body_radius * 0.2])
    head = neck + np.array([0.0, 0.0, head_r * p.head_squash * 0.9])
    b.bone("head", "body", neck)
    b.part("head", ellipsoid(head, (head_r, head_r * 0.95, head_r * p.head_squash)))
    b.part("head", sphere(head + [0.0, -head_r * 0.95, -head_r * 0.1], head_r * p.nose))
    for side, s in (("l", 1.0), ("r", -1.0)):
        out = np.array([s * np.sin(np.radians(p.ear_angle)), 0.0,
                        np.cos(np.radians(p.ear_angle))])
        ear_r = head_r * p.ear_size
        # A round ear facing forward: flat along Y.
        b.part("head", ellipsoid(head + out * (head_r * p.head_squash + ear_r * 0.5),
                                 (ear_r, ear_r * 0.2, ear_r)))
        b.contact(f"arm_{side}-to-head", f"arm_{side}.abduction", 170,
                  (f"arm_{side}.1",), ("head",))
    b.motion("head.tilt", "head", (0, 1, 0), -20, 20)
    b.motion("head.pitch", "head", (1, 0, 0), -15, 25)
    return b.build()
