"""Serpents: one long tapered chain of capsule segments lying in a gentle wave, with a head.

Z up, the head at -Y, metres. Every joint bends by the drawn angle of its half of the body
(tail-half and front-half yaw, a common pitch), so the body takes smooth S and C curves.
Contact: the whole body coiled until the head touches the body behind it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datagen.creatures.body import Body, BodyBuilder
from datagen.creatures.params import span
from datagen.creatures.shapes import ellipsoid


@dataclass(frozen=True)
class SerpentParams:
    """Drawn proportions (metres) of one serpent."""

    segments: int = span(10, 16)
    length: float = span(1.2, 2.4)
    radius: float = span(0.03, 0.07)
    taper: float = span(0.2, 0.5)
    wave: float = span(0.0, 0.05)
    head_ratio: float = span(1.2, 1.8)


def build(p: SerpentParams) -> Body:
    """The body of one serpent."""
    b = BodyBuilder()
    t = np.linspace(0.0, 1.0, p.segments + 1)
    points = np.column_stack([p.wave * p.length * np.sin(2 * np.pi * t), t * p.length,
                              np.full_like(t, p.radius)])
    radii = p.radius * (1.0 - (1.0 - p.taper) * t**2)
    # The chain runs from the tail tip (the root bone) to the head (the last bone).
    bones = b.chain("body", None, points[::-1], radii[::-1])
    half = len(bones) // 2
    b.motion("tail.yaw", tuple(bones[1:half]), (0, 0, 1), -12, 12)
    b.motion("front.yaw", tuple(bones[half:]), (0, 0, 1), -12, 12)
    b.motion("body.pitch", tuple(bones[1:]), (1, 0, 0), -3, 3)
    b.motion("head.raise", bones[-1], (-1, 0, 0), 0, 25)
    head_r = p.radius * p.head_ratio
    b.part(bones[-1], ellipsoid(points[0] - [0.0, head_r * 0.6, 0.0],
                                (head_r, head_r * 1.4, head_r * 0.7)))
    b.motion("body.coil", tuple(bones[1:]), (0, 0, 1), -5, 5)
    b.contact("coil", "body.coil", 45, tuple(bones[-2:]), tuple(bones[:-4]))
    return b.build()
