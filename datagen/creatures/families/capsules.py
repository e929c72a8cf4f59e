"""Capsule creatures, the original zero-shot set: a capsule torso, a sphere head and 2-6 capsule
limbs in random directions; half of them get a twin beside the first limb, a few centimetres
apart and bent halfway, where a surface or point-cloud Laplacian leaks weight across the gap.

Lengths are drawn in units of the torso's half length, SCALE metres; Z up. Each limb swings
about two axes at its root. Contact: the first limb swung onto the second (or its twin).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datagen.creatures.body import Body, BodyBuilder
from datagen.creatures.shapes import capsule, sphere

SCALE = 0.3
LIMBS = (2, 6)
LIMB_LENGTH = (0.8, 1.8)
LIMB_RADIUS = (0.12, 0.25)
TORSO_RADIUS = (0.35, 0.6)
HEAD_RADIUS = (0.25, 0.45)
TWIN_SHARE = 0.5
TWIN_GAP = (0.08, 0.2)


@dataclass(frozen=True)
class CapsuleParams:
    """Drawn shape of one capsule creature (torso half-length units): per limb (azimuth,
    elevation, root height, length, radius), and the twin's gap (0 without a twin)."""

    torso_radius: float
    head_radius: float
    limbs: tuple[tuple[float, float, float, float, float], ...]
    twin_gap: float

    @classmethod
    def draw(cls, rng: np.random.Generator) -> CapsuleParams:
        """Draw a creature: limb directions point away from the torso axis, mostly down."""
        torso = float(rng.uniform(*TORSO_RADIUS))
        head = float(rng.uniform(*HEAD_RADIUS))
        count = int(rng.integers(LIMBS[0], LIMBS[1] + 1))
        limbs = tuple((float(rng.uniform(0, 2 * np.pi)), float(rng.uniform(-1.2, 0.6)),
                       float(rng.uniform(-0.9, 0.7)), float(rng.uniform(*LIMB_LENGTH)),
                       float(rng.uniform(*LIMB_RADIUS))) for _ in range(count))
        twin = float(rng.uniform(*TWIN_GAP)) if rng.random() < TWIN_SHARE else 0.0
        return cls(torso, head, limbs, twin)


def _direction(azimuth: float, elevation: float) -> np.ndarray:
    return np.array([np.cos(azimuth) * np.cos(elevation), np.sin(azimuth) * np.cos(elevation),
                     np.sin(elevation)])


def _swing_axes(direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit axes perpendicular to a limb's direction."""
    first = np.cross(direction, [0.0, 0.0, 1.0])
    first = first / np.linalg.norm(first) if np.linalg.norm(first) > 1e-6 else np.array(
        [1.0, 0.0, 0.0])
    return first, np.cross(direction, first)


def build(p: CapsuleParams) -> Body:
    """The body of one capsule creature (metres)."""
    b = BodyBuilder()
    torso = p.torso_radius * SCALE
    b.bone("torso", None, (0.0, 0.0, 0.0))
    b.part("torso", capsule((0.0, 0.0, -SCALE), (0.0, 0.0, SCALE), torso))
    b.part("torso", sphere((0.0, 0.0, SCALE + SCALE * (0.8 * p.head_radius) + torso * 0.5),
                           p.head_radius * SCALE))
    limbs = []
    for i, (azimuth, elevation, height, length, radius) in enumerate(p.limbs):
        direction = _direction(azimuth, elevation)
        root = np.array([0.0, 0.0, height * SCALE]) + 0.5 * torso * direction
        name = b.bone(f"limb{i}", "torso", root)
        tip = root + length * SCALE * direction
        b.part(name, capsule(root, tip, radius * SCALE))
        for axis_name, axis in zip(("a", "b"), _swing_axes(direction), strict=True):
            b.motion(f"{name}.swing_{axis_name}", name, axis, -20, 20)
        limbs.append((root, tip, radius * SCALE))
    root, tip, radius = limbs[0]
    target, target_middle = "limb1", (limbs[1][0] + limbs[1][1]) / 2
    if p.twin_gap > 0:
        # A twin beside the first limb, parallel to it, bent halfway.
        side = np.cross(tip - root, [0.0, 0.0, 1.0])
        shift = side / np.linalg.norm(side) * (2 * radius + p.twin_gap * SCALE)
        bend = root + shift + 0.3 * (tip - root)
        b.bone("twin", "torso", root)
        b.part("twin", capsule(root, bend, radius))
        b.part("twin", capsule(bend, tip + shift, radius))
        target, target_middle = "twin", (root + tip) / 2 + shift
    # The contact motion turns the first limb about its root toward the target's middle.
    reach, toward = tip - root, target_middle - root
    axis = np.cross(reach, toward)
    if np.linalg.norm(axis) < 1e-9:
        axis = _swing_axes(reach / np.linalg.norm(reach))[0]
    cosine = reach @ toward / (np.linalg.norm(reach) * np.linalg.norm(toward))
    b.motion("limb0.reach", "limb0", axis, 0, 0)
    b.contact("limb0-to-neighbour", "limb0.reach",
              float(np.degrees(np.arccos(np.clip(cosine, -1, 1)))) + 20, ("limb0",), (target,))
    return b.build()
