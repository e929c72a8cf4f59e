"""Creatures with flat parts: a torso with two-piece flat wings, a flat vertical tail fin, flat
ears on the head, and short legs.

Z up, facing -Y, metres. Wings flap about the body's long axis and sweep back; the outer piece
bends on its own. Contact: either wing folded down onto the body.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datagen.creatures.body import Body, BodyBuilder
from datagen.creatures.params import span
from datagen.creatures.shapes import capsule, ellipsoid, plate, sphere

SIDES = (("l", 1.0), ("r", -1.0))


@dataclass(frozen=True)
class WingedParams:
    """Drawn proportions (metres) of one winged creature."""

    torso_length: float = span(0.3, 0.6)
    torso_radius: float = span(0.07, 0.13)
    wing_span: float = span(0.4, 1.0)
    wing_chord: float = span(0.15, 0.35)
    wing_thickness: float = span(0.015, 0.035)
    tip_ratio: float = span(0.2, 0.6)
    fin_size: float = span(0.1, 0.25)
    ear_size: float = span(0.04, 0.1)
    head_radius: float = span(0.05, 0.1)
    leg_length: float = span(0.08, 0.2)


def _wing(b: BodyBuilder, p: WingedParams, side: str, s: float, z: float) -> None:
    """A two-piece flat wing on the shoulder, its motions and the folded-wing contact."""
    half = p.wing_span / 2
    wing = f"wing_{side}"
    root = np.array([s * p.torso_radius * 0.5, -p.torso_length * 0.1, z + 0.3 * p.torso_radius])
    joint = root + [s * half * 0.5, p.wing_chord * 0.1, 0.0]
    tip = root + [s * half, p.wing_chord * 0.35, 0.0]
    chord = p.wing_chord
    b.bone(f"{wing}.0", "torso", root)
    b.part(f"{wing}.0", plate(np.array([
        root + [0.0, -chord / 2, 0.0], root + [0.0, chord / 2, 0.0],
        joint + [s * 0.02, chord * 0.4, 0.0], joint + [s * 0.02, -chord * 0.4, 0.0]]),
        p.wing_thickness))
    b.bone(f"{wing}.1", f"{wing}.0", joint)
    b.part(f"{wing}.1", plate(np.array([
        joint + [0.0, -chord * 0.4, 0.0], joint + [0.0, chord * 0.4, 0.0],
        tip + [0.0, chord * p.tip_ratio / 2, 0.0], tip - [0.0, chord * p.tip_ratio / 2, 0.0]]),
        p.wing_thickness * 0.8))
    b.motion(f"{wing}.flap", f"{wing}.0", (0, -s, 0), -35, 50)
    b.motion(f"{wing}.sweep", f"{wing}.0", (0, 0, s), -10, 35)
    b.motion(f"{wing}.bend", f"{wing}.1", (0, -s, 0), -30, 30)
    b.contact(f"{wing}-folded", f"{wing}.flap", -110, (f"{wing}.0", f"{wing}.1"), ("torso",))


def build(p: WingedParams) -> Body:
    """The body of one winged creature."""
    b = BodyBuilder()
    z = p.leg_length + p.torso_radius * 0.8
    center = np.array([0.0, 0.0, z])
    b.bone("torso", None, center)
    b.part("torso", ellipsoid(center, (p.torso_radius, p.torso_length / 2,
                                       p.torso_radius * 0.9)))
    for side, s in SIDES:
        _wing(b, p, side, s, z)
        leg = f"leg_{side}"
        hip = center + [s * p.torso_radius * 0.4, p.torso_length * 0.1, 0.0]
        foot = np.array([hip[0], hip[1], 0.015])
        b.bone(leg, "torso", hip)
        b.part(leg, capsule(hip, foot, p.torso_radius * 0.25, p.torso_radius * 0.15))
        b.motion(f"{leg}.swing", leg, (1, 0, 0), -25, 25)
    neck = center + [0.0, -p.torso_length * 0.45, p.torso_radius * 0.3]
    head = neck + [0.0, -p.head_radius * 0.6, p.head_radius * 0.7]
    b.bone("head", "torso", neck)
    b.part("head", sphere(head, p.head_radius))
    b.part("head", capsule(head, head + [0.0, -p.head_radius * 1.6, -p.head_radius * 0.3],
                           p.head_radius * 0.35, p.head_radius * 0.1))
    for s in (1.0, -1.0):
        base = head + [s * p.head_radius * 0.5, p.head_radius * 0.1, p.head_radius * 0.6]
        b.part("head", plate(np.array([
            base + [-s * p.ear_size * 0.3, 0.0, 0.0], base + [s * p.ear_size * 0.3, 0.0, 0.0],
            base + [s * p.ear_size * 0.3, p.ear_size * 0.3, p.ear_size]]),
            p.wing_thickness * 0.7))
    b.motion("head.pitch", "head", (1, 0, 0), -20, 30)
    b.motion("head.yaw", "head", (0, 0, 1), -40, 40)
    tail = center + [0.0, p.torso_length * 0.4, 0.0]
    b.bone("tail", "torso", tail)
    b.part("tail", plate(np.array([
        tail, tail + [0.0, p.fin_size * 0.6, p.fin_size * 0.2],
        tail + [0.0, p.fin_size, p.fin_size * 0.8], tail + [0.0, p.fin_size * 0.3,
                                                            p.fin_size * 0.9]]),
        p.wing_thickness))
    b.motion("tail.yaw", "tail", (0, 0, 1), -30, 30)
    return b.build()
