"""Character poses: the joint motions and their ranges, the pose families, bone rotations.

Pose parameters
    anny's ``local-ref`` parameterization: per bone, a rotation about the bone's head relative to
    its rest pose, in world-aligned axes (X left, Y back, Z up), carried along by the parent
    bones. A joint is set by anatomical motions in degrees, each a rotation about one axis: a
    world axis, ``twist`` (the bone's rest direction) or ``hinge`` (the elbow's rest bending
    axis, upper arm x forearm). Angles are relative to anny's rest pose, an A-pose (arms hang
    about 40 degrees from vertical, elbows bent about 40 degrees). Right-side angles are mirrored
    so that a positive angle is the same anatomical motion on both sides. A bone's motions
    compose in table order, the first outermost (the last is applied first). Spine and neck
    motions apply the same drawn angle to each listed bone. Every other bone (root, pelvis,
    clavicles, the limbs' twist bones, hands, feet, toes, head) stays at rest.

    =====================  ===================  ======  ============  ==========================
    motion                 bones                axis    free range    positive direction
    =====================  ===================  ======  ============  ==========================
    spine.flexion          spine04,03,02 each   x       -5 .. 10      bend forward
    spine.lateral          spine04,03,02 each   y       -7 .. 7       bend toward the left
    spine.twist            spine04,03,02 each   z       -8 .. 8       turn toward the left
    neck.flexion           neck01, neck02 each  x       -10 .. 15     nod forward
    neck.lateral           neck01, neck02 each  y       -8 .. 8       tilt toward the left
    neck.twist             neck01, neck02 each  z       -15 .. 15     turn toward the left
    hip.S.flexion          upperleg01.S         x       -15 .. 45     thigh forward
    hip.S.abduction        upperleg01.S         y       -5 .. 30      thigh away from the midline
    hip.S.rotation         upperleg01.S         z       -30 .. 30     toes inward
    knee.S.flexion         lowerleg01.S         x       0 .. 100      shank backward
    shoulder.S.flexion     upperarm01.S         x       -30 .. 70     arm forward
    shoulder.S.abduction   upperarm01.S         y       -10 .. 80     arm up and out, sideways
    shoulder.S.rotation    upperarm01.S         twist   -30 .. 30     about the upper arm
    elbow.S.flexion        lowerarm01.S         hinge   -35 .. 80     forearm toward upper arm
    =====================  ===================  ======  ============  ==========================

Pose families
    Pose 0 of every subject is the rest pose (all angles 0): the reference the contact gaps are
    measured against. Poses 1, 2, 3, ... cycle through these families:

    arms-against-body
        a free pose, then on one arm (either side) or, one time in three, both arms, shoulder
        flexion is redrawn in -15 .. 25 and shoulder abduction is swept from 0 down to -70 in
        2.5 degree steps; it stops at the first angle where the arm touches the torso (see
        `datagen.characters.contacts`), so thin and heavy bodies both end touching rather than
        deeply interpenetrating.
    legs-crossed
        a free pose, then the legs are redrawn: the crossing leg (drawn side) takes hip flexion
        20 .. 40, hip rotation -10 .. 10, knee flexion 0 .. 25; the standing leg hip flexion
        -5 .. 5, abduction 0 .. 5, knee flexion 0 .. 10; the crossing hip's abduction is swept from
        0 down to -45 in 2.5 degree steps until the crossing leg touches the standing leg.
    free
        every motion uniform in its free range.

Pose p of subject s draws from ``numpy.random.default_rng([seed, s, p])``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from scipy.spatial.transform import Rotation

SIDES = ("L", "R")

Axes = dict[tuple[str, str], np.ndarray]


@dataclass(frozen=True)
class Motion:
    """One anatomical motion: a rotation of `bones` about `axis`, drawn in `free` (degrees).

    `sign` maps the anatomical angle to a rotation angle about the axis. Mirroring left to right
    flips the y and z components of a rotation vector and the sign of a twist; a hinge axis,
    computed per side, is mirrored already."""

    name: str
    bones: tuple[str, ...]
    axis: str
    sign: float
    free: tuple[float, float]


def _side_motions(side: str) -> list[Motion]:
    """The limb motions of one side, named e.g. ``hip.L.flexion``."""
    mirror = 1.0 if side == "L" else -1.0
    return [
        Motion(f"hip.{side}.flexion", (f"upperleg01.{side}",), "x", -1.0, (-15.0, 45.0)),
        Motion(f"hip.{side}.abduction", (f"upperleg01.{side}",), "y", -mirror, (-5.0, 30.0)),
        Motion(f"hip.{side}.rotation", (f"upperleg01.{side}",), "z", -mirror, (-30.0, 30.0)),
        Motion(f"knee.{side}.flexion", (f"lowerleg01.{side}",), "x", 1.0, (0.0, 100.0)),
        Motion(f"shoulder.{side}.flexion", (f"upperarm01.{side}",), "x", -1.0, (-30.0, 70.0)),
        Motion(f"shoulder.{side}.abduction", (f"upperarm01.{side}",), "y", -mirror, (-10.0, 80.0)),
        Motion(f"shoulder.{side}.rotation", (f"upperarm01.{side}",), "twist", mirror,
               (-30.0, 30.0)),
        Motion(f"elbow.{side}.flexion", (f"lowerarm01.{side}",), "hinge", 1.0, (-35.0, 80.0)),
    ]


_SPINE = ("spine04", "spine03", "spine02")
_NECK = ("neck01", "neck02")
MOTIONS: tuple[Motion, ...] = (
    Motion("spine.flexion", _SPINE, "x", 1.0, (-5.0, 10.0)),
    Motion("spine.lateral", _SPINE, "y", 1.0, (-7.0, 7.0)),
    Motion("spine.twist", _SPINE, "z", 1.0, (-8.0, 8.0)),
    Motion("neck.flexion", _NECK, "x", 1.0, (-10.0, 15.0)),
    Motion("neck.lateral", _NECK, "y", 1.0, (-8.0, 8.0)),
    Motion("neck.twist", _NECK, "z", 1.0, (-15.0, 15.0)),
    *_side_motions("L"),
    *_side_motions("R"),
)

FAMILY_CYCLE = ("arms-against-body", "legs-crossed", "free")
ARMS_AGAINST_BODY_RANGES = {"shoulder.{arm}.flexion": (-15.0, 25.0)}
SWEEP_STEP = 2.5
ARM_SWEEP = (0.0, -70.0)
LEGS_CROSSED_RANGES = {
    "hip.{cross}.flexion": (20.0, 40.0),
    "hip.{cross}.rotation": (-10.0, 10.0),
    "knee.{cross}.flexion": (0.0, 25.0),
    "hip.{stand}.flexion": (-5.0, 5.0),
    "hip.{stand}.abduction": (0.0, 5.0),
    "knee.{stand}.flexion": (0.0, 10.0),
}
LEG_SWEEP = (0.0, -45.0)


def _redraw(rng: np.random.Generator, angles: dict[str, float],
            ranges: dict[str, tuple[float, float]], **sides: str) -> None:
    """Draw the motions of `ranges` (names with ``{side}`` fields filled from `sides`) anew,
    uniform in their ranges."""
    for template, low_high in ranges.items():
        angles[template.format(**sides)] = float(rng.uniform(*low_high))


@dataclass(frozen=True)
class PoseDraw:
    """A pose's drawn angles (degrees) and, for contact families, the abduction sweep to run:
    the motions swept together, the angles tried, and which part must touch which."""

    family: str
    angles: dict[str, float]
    sweep_motions: tuple[str, ...] = ()
    sweep_pairs: tuple[tuple[str, str], ...] = ()
    sweep_range: tuple[float, float] = (0.0, 0.0)


def draw_pose(seed: int, subject: int, pose: int) -> PoseDraw:
    """Pose `pose` of `subject`: the rest pose for pose 0, else a draw of its family."""
    if pose == 0:
        return PoseDraw("rest", {motion.name: 0.0 for motion in MOTIONS})
    family = FAMILY_CYCLE[(pose - 1) % len(FAMILY_CYCLE)]
    rng = np.random.default_rng([seed, subject, pose])
    angles = {motion.name: float(rng.uniform(*motion.free)) for motion in MOTIONS}
    if family == "arms-against-body":
        arms = SIDES if rng.random() < 1 / 3 else (SIDES[int(rng.integers(2))],)
        for arm in arms:
            _redraw(rng, angles, ARMS_AGAINST_BODY_RANGES, arm=arm)
        return PoseDraw(
            family,
            angles,
            tuple(f"shoulder.{arm}.abduction" for arm in arms),
            tuple((f"arm.{arm}", "torso") for arm in arms),
            ARM_SWEEP,
        )
    if family == "legs-crossed":
        cross, stand = SIDES if rng.random() < 0.5 else SIDES[::-1]
        _redraw(rng, angles, LEGS_CROSSED_RANGES, cross=cross, stand=stand)
        return PoseDraw(
            family,
            angles,
            (f"hip.{cross}.abduction",),
            ((f"leg.{cross}", f"leg.{stand}"),),
            LEG_SWEEP,
        )
    return PoseDraw(family, angles)


def joint_axes(model: Any, heads: np.ndarray) -> Axes:
    """The rest-pose shoulder twist axes (shoulder to elbow) and elbow hinge axes (upper arm x
    forearm) of both sides, keyed by (bone, axis name), from the rest bone heads."""
    axes: Axes = {}
    for side in SIDES:
        shoulder, elbow, wrist = (
            heads[model.bone_labels.index(f"{name}.{side}")]
            for name in ("upperarm01", "lowerarm01", "wrist")
        )
        twist = elbow - shoulder
        hinge = np.cross(elbow - shoulder, wrist - elbow)
        axes[(f"upperarm01.{side}", "twist")] = twist / np.linalg.norm(twist)
        axes[(f"lowerarm01.{side}", "hinge")] = hinge / np.linalg.norm(hinge)
    return axes


def _axis_vector(axes: Axes, bone: str, axis: str) -> np.ndarray:
    """The unit rotation axis of a motion on `bone`."""
    if axis in ("twist", "hinge"):
        return axes[(bone, axis)]
    return np.eye(3)["xyz".index(axis)]


def bone_rotations(axes: Axes, angles: dict[str, float]) -> dict[str, np.ndarray]:
    """Per-bone rotation vectors (radians, local-ref frame) for anatomical `angles` (degrees),
    given the subject's `joint_axes`."""
    steps = [
        (bone, np.deg2rad(motion.sign * angles[motion.name])
         * _axis_vector(axes, bone, motion.axis))
        for motion in MOTIONS
        for bone in motion.bones
    ]
    matrices = Rotation.from_rotvec(np.array([rotvec for _, rotvec in steps])).as_matrix()
    composed: dict[str, np.ndarray] = {}
    for (bone, _), matrix in zip(steps, matrices, strict=True):
        composed[bone] = composed[bone] @ matrix if bone in composed else matrix
    rotvecs = Rotation.from_matrix(np.stack(list(composed.values()))).as_rotvec()
    return dict(zip(composed, rotvecs, strict=True))


def pose_tensor(model: Any, rotations: list[dict[str, np.ndarray]]) -> torch.Tensor:
    """The [B, bones, 4, 4] pose_parameters tensor for per-bone rotation vectors."""
    poses = np.tile(np.eye(4), (len(rotations), len(model.bone_labels), 1, 1))
    batch, bones = np.array(
        [(b, model.bone_labels.index(bone)) for b, pose in enumerate(rotations) for bone in pose]
    ).T
    rotvecs = np.array([rotvec for pose in rotations for rotvec in pose.values()])
    poses[batch, bones, :3, :3] = Rotation.from_rotvec(rotvecs).as_matrix()
    return torch.from_numpy(poses).to(model.dtype)
