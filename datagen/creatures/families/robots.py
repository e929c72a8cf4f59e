"""Blocky hard-edged figures (robots, toys): boxes for the torso, pelvis, head, arm and leg
segments, hands and feet, with an antenna; the seams keep their creases.

Z up, facing -Y, metres. Contacts: either arm against the torso, the legs pressed together.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datagen.creatures.body import Body, BodyBuilder
from datagen.creatures.params import span
from datagen.creatures.shapes import box

SIDES = (("l", 1.0), ("r", -1.0))
ARM_GAP = 0.05
LEG_GAP = 0.06


@dataclass(frozen=True)
class RobotParams:
    """Drawn proportions (metres) of one robot."""

    leg_length: float = span(0.35, 0.8)
    leg_width: float = span(0.07, 0.16)
    torso_width: float = span(0.3, 0.6)
    torso_depth: float = span(0.15, 0.35)
    torso_height: float = span(0.3, 0.6)
    arm_length: float = span(0.3, 0.65)
    arm_width: float = span(0.05, 0.12)
    head_size: float = span(0.12, 0.3)
    antenna: float = span(0.05, 0.2)


def _segment(b: BodyBuilder, bone: str, top: np.ndarray, length: float,
             width: float) -> np.ndarray:
    """A box hanging `length` down from `top` on `bone`, overlapping its parent by a bit;
    returns its lower end."""
    b.part(bone, box(top - [0.0, 0.0, length / 2 - width * 0.15], (width, width, length)))
    return top - [0.0, 0.0, length]


def _leg(b: BodyBuilder, p: RobotParams, side: str, s: float, hip_z: float) -> None:
    """A thigh, a shin and a foot, LEG_GAP from the other leg, and their motions."""
    leg = f"leg_{side}"
    hip = np.array([s * (p.leg_width / 2 + LEG_GAP / 2), 0.0, hip_z])
    b.bone(f"{leg}.0", "torso", hip)
    knee = _segment(b, f"{leg}.0", hip, p.leg_length / 2, p.leg_width)
    b.bone(f"{leg}.1", f"{leg}.0", knee)
    ankle = _segment(b, f"{leg}.1", knee + [0.0, 0.0, p.leg_width * 0.3],
                     p.leg_length / 2 - p.leg_width * 0.1, p.leg_width * 0.9)
    b.part(f"{leg}.1", box(ankle + [0.0, -p.leg_width * 0.4, p.leg_width * 0.25],
                           (p.leg_width * 1.1, p.leg_width * 2.0, p.leg_width * 0.5)))
    b.motion(f"{leg}.flexion", f"{leg}.0", (-1, 0, 0), -15, 40)
    b.motion(f"{leg}.abduction", f"{leg}.0", (0, -s, 0), 0, 20)
    b.motion(f"{leg}.knee", f"{leg}.1", (1, 0, 0), 0, 60)


def _arm(b: BodyBuilder, p: RobotParams, side: str, s: float, top_z: float) -> None:
    """A shoulder block, an upper arm, a forearm and a hand, their motions and the contact
    that brings the arm in against the torso."""
    arm = f"arm_{side}"
    # The arm hangs ARM_GAP clear of the torso; the shoulder block bridges the gap.
    inner = p.torso_width / 2 - 0.2 * p.arm_width
    outer = p.torso_width / 2 + ARM_GAP + p.arm_width
    shoulder = np.array([s * (outer - p.arm_width / 2), 0.0, top_z - p.arm_width * 0.6])
    b.bone(f"{arm}.0", "torso", shoulder)
    b.part(f"{arm}.0", box((s * (inner + outer) / 2, 0.0, shoulder[2]),
                           (outer - inner, p.arm_width * 1.2, p.arm_width * 1.2)))
    elbow = _segment(b, f"{arm}.0", shoulder, p.arm_length / 2, p.arm_width)
    b.bone(f"{arm}.1", f"{arm}.0", elbow)
    wrist = _segment(b, f"{arm}.1", elbow + [0.0, 0.0, p.arm_width * 0.3],
                     p.arm_length / 2, p.arm_width * 0.85)
    b.part(f"{arm}.1", box(wrist + [0.0, 0.0, p.arm_width * 0.3], (p.arm_width * 1.2,) * 3))
    b.motion(f"{arm}.flexion", f"{arm}.0", (-1, 0, 0), -30, 70)
    b.motion(f"{arm}.abduction", f"{arm}.0", (0, -s, 0), 0, 70)
    b.motion(f"{arm}.elbow", f"{arm}.1", (-1, 0, 0), 0, 90)
    b.contact(f"{arm}-to-body", f"{arm}.abduction", -30, (f"{arm}.0", f"{arm}.1"), ("torso",))


def build(p: RobotParams) -> Body:
    """The body of one robot."""
    b = BodyBuilder()
    hip_z = p.leg_length + p.leg_width * 0.4
    b.bone("torso", None, (0.0, 0.0, hip_z))
    pelvis_h = p.leg_width * 1.2
    b.part("torso", box((0.0, 0.0, hip_z + pelvis_h / 2),
                        (max(p.torso_width * 0.7, 2 * p.leg_width + LEG_GAP), p.torso_depth * 0.8,
                         pelvis_h)))
    chest_z = hip_z + pelvis_h * 0.8 + p.torso_height / 2
    b.part("torso", box((0.0, 0.0, chest_z), (p.torso_width, p.torso_depth, p.torso_height)))
    top_z = chest_z + p.torso_height / 2
    for side, s in SIDES:
        _leg(b, p, side, s, hip_z + pelvis_h * 0.3)
        _arm(b, p, side, s, top_z)
    b.contact("legs-together", "leg_l.abduction", -25, ("leg_l.0", "leg_l.1"),
              ("leg_r.0", "leg_r.1"))
    b.bone("head", "torso", (0.0, 0.0, top_z))
    b.part("head", box((0.0, 0.0, top_z + p.head_size * 0.15),
                       (p.head_size * 0.4, p.head_size * 0.4, p.head_size * 0.5)))
    head_z = top_z + p.head_size * 0.3 + p.head_size / 2
    b.part("head", box((0.0, 0.0, head_z), (p.head_size * 1.1, p.head_size, p.head_size)))
    b.part("head", box((0.0, 0.0, head_z + p.head_size / 2 + p.antenna / 2 - 0.01),
                       (0.025, 0.025, p.antenna)))
    b.motion("head.yaw", "head", (0, 0, 1), -60, 60)
    b.motion("head.pitch", "head", (1, 0, 0), -20, 20)
    return b.build(smooth_seams=False)
