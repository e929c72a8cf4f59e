"""Bipeds with tails: an upright torso on two legs, two arms, a neck and head, a long tail.

Z up, facing -Y, metres. Contacts: either arm brought in against the torso, one leg crossed
onto the other, the tail swung round onto the legs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datagen.creatures.body import Body, BodyBuilder
from datagen.creatures.params import span
from datagen.creatures.shapes import capsule, ellipsoid, sphere

SIDES = (("l", 1.0), ("r", -1.0))
# Clearance between the legs at the hips, so that crossing them is a contact.
LEG_GAP = 0.05


@dataclass(frozen=True)
class TailedBipedParams:
    """Drawn proportions (metres) of one biped with a tail."""

    leg_length: float = span(0.45, 0.9)
    leg_radius: float = span(0.04, 0.08)
    torso_length: float = span(0.35, 0.7)
    torso_radius: float = span(0.1, 0.2)
    belly: float = span(0.9, 1.4)
    arm_length: float = span(0.3, 0.7)
    arm_radius: float = span(0.025, 0.055)
    head_radius: float = span(0.08, 0.15)
    tail_length: float = span(0.3, 0.9)
    tail_radius: float = span(0.02, 0.06)
    tail_segments: int = span(3, 5)


def add_arms(b: BodyBuilder, parent: str, shoulder_z: float, half_width: float,
             length: float, radius: float, contact_with: tuple[str, ...]) -> None:
    """Two two-segment arms hanging 25 degrees out from vertical, their motions, and for each
    a contact that brings it in against `contact_with`."""
    for side, s in SIDES:
        top = np.array([s * half_width, 0.0, shoulder_z])
        direction = np.array([s * np.sin(np.radians(25)), 0.0, -np.cos(np.radians(25))])
        elbow = top + direction * length / 2
        hand = elbow + direction * length / 2 + np.array([0.0, -0.1 * length, 0.0])
        name = f"arm_{side}"
        b.chain(name, parent, np.array([top, elbow, hand]),
                np.array([radius * 1.2, radius, radius * 0.85]))
        b.part(f"{name}.1", sphere(hand, radius * 1.2))
        b.motion(f"{name}.flexion", f"{name}.0", (-1, 0, 0), -30, 60)
        b.motion(f"{name}.abduction", f"{name}.0", (0, -s, 0), -10, 70)
        b.motion(f"{name}.elbow", f"{name}.1", (-1, 0, 0), 0, 90)
        b.contact(f"{name}-to-body", f"{name}.abduction", -80, (f"{name}.0", f"{name}.1"),
                  contact_with)


def add_legs(b: BodyBuilder, parent: str, hip_z: float, half_width: float, length: float,
             radius: float) -> None:
    """Two two-segment legs with feet, their motions, and a legs-crossed contact."""
    for side, s in SIDES:
        top = np.array([s * half_width, 0.0, hip_z])
        knee = top + np.array([0.0, -0.03, -length / 2])
        ankle = np.array([s * half_width, 0.0, radius])
        name = f"leg_{side}"
        b.chain(name, parent, np.array([top, knee, ankle]),
                np.array([radius * 1.3, radius, radius * 0.8]))
        b.part(f"{name}.1", capsule(ankle, ankle + np.array([0.0, -2.5 * radius, 0.0]),
                                    radius * 0.8))
        b.motion(f"{name}.flexion", f"{name}.0", (-1, 0, 0), -15, 45)
        b.motion(f"{name}.abduction", f"{name}.0", (0, -s, 0), -5, 25)
        b.motion(f"{name}.knee", f"{name}.1", (1, 0, 0), 0, 70)
    b.contact("legs-crossed", "leg_l.abduction", -50, ("leg_l.0", "leg_l.1"),
              ("leg_r.0", "leg_r.1"))


def build(p: TailedBipedParams) -> Body:
    """The body of one biped with a tail."""
    b = BodyBuilder()
    hip_z = p.leg_length
    pelvis = np.array([0.0, 0.0, hip_z])
    chest = pelvis + np.array([0.0, 0.0, p.torso_length])
    b.bone("torso", None, pelvis)
    b.part("torso", capsule(pelvis, chest, p.torso_radius * p.belly, p.torso_radius))
    add_legs(b, "torso", hip_z, p.leg_radius * 1.3 + LEG_GAP / 2, p.leg_length, p.leg_radius)
    add_arms(b, "torso", chest[2], p.torso_radius + p.arm_radius * 0.6, p.arm_length,
             p.arm_radius, ("torso",))
    neck = chest + np.array([0.0, 0.0, p.torso_radius * 0.6])
    b.bone("head", "torso", neck)
    b.part("head", ellipsoid(neck + np.array([0.0, -0.2, 1.0]) * p.head_radius,
                             (p.head_radius, p.head_radius * 1.2, p.head_radius)))
    b.part("head", capsule(chest, neck + [0.0, 0.0, p.head_radius * 0.5],
                           p.torso_radius * 0.45))
    b.motion("head.pitch", "head", (1, 0, 0), -25, 30)
    b.motion("head.yaw", "head", (0, 0, 1), -45, 45)
    step = p.tail_length / p.tail_segments
    start = pelvis + np.array([0.0, p.torso_radius * 0.5, 0.0])
    tail = start + np.outer(np.arange(p.tail_segments + 1), [0.0, step, -step * 0.5])
    tail[:, 2] = np.maximum(tail[:, 2], p.tail_radius * 1.2)
    bones = b.chain("tail", "torso", tail,
                    np.linspace(p.tail_radius * 1.4, p.tail_radius * 0.6, p.tail_segments + 1))
    b.motion("tail.curl", tuple(bones), (0, 0, 1), -15, 15)
    b.motion("tail.lift", tuple(bones), (1, 0, 0), -5, 15)
    b.contact("tail-to-legs", "tail.curl", 60, tuple(bones[1:]),
              ("leg_l.0", "leg_l.1", "leg_r.0", "leg_r.1"))
    return b.build()
