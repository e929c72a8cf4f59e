"""Many-legged and many-armed creatures: a segmented trunk along Y with a pair of splayed
two-segment legs on each segment, 0-3 pairs of raised arms at the front, and a head.

Z up, the head at -Y, metres. Contacts: a leg swung onto its neighbour behind it, the first
arms swung together.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datagen.creatures.body import Body, BodyBuilder
from datagen.creatures.params import span
from datagen.creatures.shapes import ellipsoid, sphere

SIDES = (("l", 1.0), ("r", -1.0))


@dataclass(frozen=True)
class MultipedParams:
    """Drawn proportions (metres) and limb counts of one many-legged creature."""

    leg_pairs: int = span(3, 6)
    arm_pairs: int = span(0, 3)
    segment_length: float = span(0.12, 0.22)
    trunk_radius: float = span(0.06, 0.11)
    leg_length: float = span(0.25, 0.5)
    leg_radius: float = span(0.015, 0.03)
    leg_lift: float = span(0.15, 0.35)
    arm_length: float = span(0.2, 0.4)
    arm_radius: float = span(0.018, 0.035)
    head_radius: float = span(0.07, 0.12)


def _leg_points(root: np.ndarray, s: float, length: float, lift: float) -> np.ndarray:
    """Hip, knee, foot of a splayed leg: up and out to the knee, then down to the ground."""
    knee = root + np.array([s * length * 0.45, 0.0, length * lift])
    foot = np.array([root[0] + s * length * 0.75, root[1], 0.02])
    return np.array([root, knee, foot])


def build(p: MultipedParams) -> Body:
    """The body of one many-legged creature."""
    b = BodyBuilder()
    height = p.leg_length * 0.45
    n = p.leg_pairs
    centers = [np.array([0.0, i * p.segment_length, height]) for i in range(n)]
    trunk = []
    for i, center in enumerate(centers):
        name = b.bone(f"trunk.{i}", trunk[-1] if trunk else None,
                      center - [0.0, p.segment_length / 2, 0.0])
        trunk.append(name)
        b.part(name, ellipsoid(center, (p.trunk_radius, p.segment_length * 0.75,
                                        p.trunk_radius * 0.8)))
        for side, s in SIDES:
            leg = f"leg{i}_{side}"
            root = center + np.array([s * p.trunk_radius * 0.7, 0.0, 0.0])
            b.chain(leg, name, _leg_points(root, s, p.leg_length, p.leg_lift),
                    np.array([1.2, 1.0, 0.6]) * p.leg_radius)
            b.motion(f"{leg}.swing", f"{leg}.0", (0, 0, s), -20, 20)
            b.motion(f"{leg}.lift", f"{leg}.0", (0, -s, 0), -10, 20)
            b.motion(f"{leg}.knee", f"{leg}.1", (0, s, 0), -15, 15)
        if i < n - 1:
            b.motion(f"trunk.{i}.yaw", name, (0, 0, 1), -8, 8)
    for i in range(n - 1):
        b.contact(f"leg{i}-to-leg{i + 1}", f"leg{i}_l.swing", 60, (f"leg{i}_l.0", f"leg{i}_l.1"),
                  (f"leg{i + 1}_l.0", f"leg{i + 1}_l.1"))
    front = centers[0] - [0.0, p.segment_length * 0.6, 0.0]
    for j in range(p.arm_pairs):
        for side, s in SIDES:
            arm = f"arm{j}_{side}"
            root = front + np.array([s * (p.trunk_radius * 0.6 + p.arm_radius),
                                     j * p.segment_length * 0.5,
                                     p.trunk_radius * 0.5])
            reach = np.array([s * 0.5, -0.5, 0.8 - 0.3 * j])
            reach /= np.linalg.norm(reach)
            points = np.array([root, root + reach * p.arm_length / 2,
                               root + reach * p.arm_length / 2 + [0.0, -p.arm_length / 2, 0.0]])
            b.chain(arm, "trunk.0", points, np.array([1.2, 1.0, 0.8]) * p.arm_radius)
            b.part(f"{arm}.1", sphere(points[-1], p.arm_radius * 1.3))
            b.motion(f"{arm}.raise", f"{arm}.0", (1, 0, 0), -25, 25)
            b.motion(f"{arm}.spread", f"{arm}.0", (0, 0, -s), -20, 20)
            b.motion(f"{arm}.elbow", f"{arm}.1", (-s, 0, 0), -30, 30)
        b.contact(f"arms{j}-together", f"arm{j}_l.spread", 70, (f"arm{j}_l.0", f"arm{j}_l.1"),
                  (f"arm{j}_r.0", f"arm{j}_r.1"))
    b.bone("head", "trunk.0", front)
    b.part("head", sphere(front - [0.0, p.head_radius * 0.5, -p.head_radius * 0.2],
                          p.head_radius))
    b.motion("head.pitch", "head", (1, 0, 0), -20, 20)
    return b.build()
