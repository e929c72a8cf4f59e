"""Tentacled creatures: a round mantle with 4-8 long tapered tentacles that leave its underside
radially and curve down to the ground.

Z up, metres. Each tentacle curls (every segment about its tangential axis) and swings about
Z. Contact: a tentacle swung onto its neighbour.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datagen.creatures.body import Body, BodyBuilder
from datagen.creatures.params import span
from datagen.creatures.shapes import ellipsoid


@dataclass(frozen=True)
class TentacledParams:
    """Drawn proportions (metres) and tentacle count of one tentacled creature."""

    tentacles: int = span(4, 8)
    segments: int = span(4, 7)
    mantle_radius: float = span(0.12, 0.25)
    mantle_height: float = span(1.0, 1.8)
    tentacle_length: float = span(0.4, 0.9)
    tentacle_radius: float = span(0.025, 0.05)
    spread: float = span(0.4, 0.9)


def _tentacle(p: TentacledParams, angle: float) -> np.ndarray:
    """Joint points of a tentacle leaving the mantle at azimuth `angle`: out, then down."""
    radial = np.array([np.cos(angle), np.sin(angle), 0.0])
    lift = p.tentacle_length * 0.45 + p.mantle_radius * 0.5
    root = radial * p.mantle_radius * 0.5 + [0.0, 0.0, lift]
    t = np.linspace(0.0, 1.0, p.segments + 1)[:, None]
    out = radial * (p.tentacle_length * p.spread * t)
    down = np.array([0.0, 0.0, -1.0]) * p.tentacle_length * 0.4 * t**2
    points = root + out + down
    points[:, 2] = np.maximum(points[:, 2], p.tentacle_radius)
    return points


def build(p: TentacledParams) -> Body:
    """The body of one tentacled creature."""
    b = BodyBuilder()
    center = np.array([0.0, 0.0, p.tentacle_length * 0.45 + p.mantle_radius * 0.6])
    b.bone("mantle", None, center)
    b.part("mantle", ellipsoid(center + [0.0, 0.0, p.mantle_radius * 0.4],
                               (p.mantle_radius, p.mantle_radius,
                                p.mantle_radius * p.mantle_height)))
    step = 2 * np.pi / p.tentacles
    for i in range(p.tentacles):
        angle = i * step
        name = f"tentacle{i}"
        bones = b.chain(name, "mantle", _tentacle(p, angle),
                        p.tentacle_radius * np.linspace(1.4, 0.4, p.segments + 1))
        tangent = (-np.sin(angle), np.cos(angle), 0.0)
        b.motion(f"{name}.curl", tuple(bones[1:]), tangent, -12, 12)
        b.motion(f"{name}.swing", bones[0], (0, 0, 1), -12, 12)
    for i in range(p.tentacles):
        neighbour = (i + 1) % p.tentacles
        b.contact(f"tentacle{i}-to-{neighbour}", f"tentacle{i}.swing",
                  np.degrees(step) * 1.2, tuple(f"tentacle{i}.{k}" for k in range(
                      1, p.segments)), tuple(f"tentacle{neighbour}.{k}" for k in range(
                          1, p.segments)))
    return b.build()
