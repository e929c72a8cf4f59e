"""Quadrupeds: a tapered torso on four two-segment legs, a neck and head, a tail.

Z up, the animal faces -Y, metres. Contacts: the two front legs or the two hind legs swung
together, the head bent down onto the front legs, the tail curled under onto the hind legs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datagen.creatures.body import Body, BodyBuilder
from datagen.creatures.params import span
from datagen.creatures.shapes import capsule, ellipsoid

# Clearance between the legs of a pair at the torso, so that swinging them together is a contact.
LEG_GAP = 0.05


@dataclass(frozen=True)
class QuadrupedParams:
    """Drawn proportions (metres) of one quadruped."""

    body_length: float = span(0.5, 1.2)
    chest_radius: float = span(0.12, 0.22)
    hip_ratio: float = span(0.7, 1.0)
    leg_length: float = span(0.3, 0.7)
    leg_radius: float = span(0.035, 0.07)
    stance: float = span(0.4, 0.8)
    neck_length: float = span(0.1, 0.4)
    head_radius: float = span(0.08, 0.16)
    snout: float = span(1.0, 1.8)
    tail_length: float = span(0.1, 0.6)
    tail_radius: float = span(0.015, 0.04)
    tail_segments: int = span(2, 4)


def build(p: QuadrupedParams) -> Body:
    """The body of one quadruped."""
    b = BodyBuilder()
    height = p.leg_length + p.chest_radius * 0.6
    chest = np.array([0.0, -p.body_length / 2, height])
    hip = np.array([0.0, p.body_length / 2, height])
    b.bone("torso", None, (0.0, 0.0, height))
    b.part("torso", capsule(chest, hip, p.chest_radius, p.chest_radius * p.hip_ratio))
    for end, y, radius in (("front", chest[1] * 0.85, p.chest_radius),
                           ("hind", hip[1] * 0.85, p.chest_radius * p.hip_ratio)):
        for side, s in (("l", 1.0), ("r", -1.0)):
            half = max(radius * p.stance, p.leg_radius * 1.3 + LEG_GAP / 2)
            top = np.array([s * half, y, height - radius * 0.3])
            knee = top + np.array([0.0, 0.08 * (1 if end == "front" else -1), -p.leg_length / 2])
            foot = np.array([top[0], y, 0.0]) + np.array([0.0, 0.0, p.leg_radius * 0.8])
            name = f"{end}_{side}"
            b.chain(name, "torso", np.array([top, knee, foot]),
                    np.array([p.leg_radius * 1.3, p.leg_radius, p.leg_radius * 0.85]))
            b.motion(f"{name}.swing", f"{name}.0", (1, 0, 0), -30, 30)
            b.motion(f"{name}.spread", f"{name}.0", (0, -s, 0), -10, 20)
            b.motion(f"{name}.knee", f"{name}.1", (1 if end == "front" else -1, 0, 0), 0, 45)
        b.contact(f"{end}-legs", f"{end}_l.spread", -45, (f"{end}_l.0", f"{end}_l.1"),
                  (f"{end}_r.0", f"{end}_r.1"))
    neck_top = chest + np.array([0.0, -p.neck_length * 0.6, p.neck_length])
    b.bone("neck", "torso", chest + np.array([0.0, -p.chest_radius * 0.5, 0.0]))
    b.part("neck", capsule(chest, neck_top, p.chest_radius * 0.55, p.head_radius * 0.6))
    b.bone("head", "neck", neck_top)
    b.part("head", ellipsoid(neck_top + np.array([0.0, -p.head_radius * 0.5, 0.0]),
                             (p.head_radius, p.head_radius * p.snout, p.head_radius * 0.9)))
    b.motion("neck.pitch", "neck", (1, 0, 0), -20, 35)
    b.motion("neck.yaw", "neck", (0, 0, 1), -35, 35)
    b.motion("head.pitch", "head", (1, 0, 0), -20, 30)
    b.contact("head-to-legs", "neck.pitch", 90, ("head",),
              ("torso", "front_l.0", "front_l.1", "front_r.0", "front_r.1"))
    step = p.tail_length / p.tail_segments
    tail = hip + np.outer(np.arange(p.tail_segments + 1), [0.0, step, -step * 0.3])
    tail[0] -= [0.0, p.chest_radius * 0.3, 0.0]
    tail_bones = b.chain("tail", "torso", tail,
                         np.linspace(p.tail_radius * 1.5, p.tail_radius, p.tail_segments + 1))
    b.motion("tail.curl", tuple(tail_bones), (1, 0, 0), -25, 20)
    b.motion("tail.yaw", tail_bones[0], (0, 0, 1), -40, 40)
    b.contact("tail-to-legs", "tail.curl", -70, tuple(tail_bones[1:]),
              ("hind_l.0", "hind_l.1", "hind_r.0", "hind_r.1"))
    return b.build()
