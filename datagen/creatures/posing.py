"""Posing a rest mesh: bone transforms from motion angles, linear blend skinning, contact
sweeps, and the pose draws of an instance.

A motion's angle rotates each of its bones about the bone's pivot, about the motion's axis in
the rest frame (bones compose their motions in body order); a bone's world transform is its
parent's times its own. Skinning moves each vertex by the weight-blended bone transforms, so the
faces, and with them the vertex correspondence, never change.

Pose families
    rest
        pose-00 of every instance: all angles 0.
    free
        every motion uniform in its range.
    contact
        a free pose, then one of the body's contacts: its motion is swept from the drawn angle
        toward the contact's target in steps of SWEEP_STEP over the motion's bone count, and
        the first step where the two bone groups come within TOUCH_DISTANCE is refined by
        bisection, so the parts end touching rather than deeply interpenetrating. A sweep
        that never touches keeps the drawn angle (the pose is then labelled free).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from datagen.creatures.body import Body, Contact, Motion
from datagen.creatures.rest import RestMesh
from schemas.conventions import TOUCH_DISTANCE

SWEEP_STEP = 4.0
BISECTIONS = 6
# Vertices of the first group this close to the second at rest never count for the gap (the
# seam where a limb joins the body touches it in every pose).
REST_GAP = 0.04


def bone_transforms(body: Body, angles: dict[str, float]) -> np.ndarray:
    """[bones, 4, 4] world transforms of the bones for motion angles in degrees."""
    local = [np.eye(3) for _ in body.bones]
    for motion in body.motions:
        angle = angles.get(motion.name, 0.0)
        if angle:
            rotation = Rotation.from_rotvec(np.radians(angle) * np.asarray(motion.axis))
            for name in motion.bones:
                index = body.bone_index(name)
                local[index] = local[index] @ rotation.as_matrix()
    world = np.zeros((len(body.bones), 4, 4))
    for index, bone in enumerate(body.bones):
        pivot = np.asarray(bone.pivot)
        own = np.eye(4)
        own[:3, :3] = local[index]
        own[:3, 3] = pivot - local[index] @ pivot
        world[index] = own if bone.parent < 0 else world[bone.parent] @ own
    return world


def skin(rest: RestMesh, transforms: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
    """[V, 3] vertices (only `rows` when given) moved by the weight-blended bone transforms."""
    weights = rest.sparse_weights if rows is None else rest.sparse_weights[rows]
    vertices = rest.vertices if rows is None else rest.vertices[rows]
    blended = (weights @ transforms[:, :3, :].reshape(len(transforms), 12)).reshape(-1, 3, 4)
    return np.einsum("vij,vj->vi", blended[:, :, :3], vertices) + blended[:, :, 3]


def posed(body: Body, rest: RestMesh, angles: dict[str, float],
          rows: np.ndarray | None = None) -> np.ndarray:
    """The rest mesh's vertices (only `rows` when given) in the pose `angles`; exactly the
    rest vertices when every angle is 0."""
    if not any(angles.values()):
        return (rest.vertices if rows is None else rest.vertices[rows]).copy()
    return skin(rest, bone_transforms(body, angles), rows)


def body_motion(body: Body, name: str) -> Motion:
    """The motion of `body` called `name`."""
    return next(m for m in body.motions if m.name == name)


@dataclass(frozen=True, eq=False)
class ContactSets:
    """Vertex indices of a contact's two bone groups (first group without its rest seam)."""

    first: np.ndarray
    second: np.ndarray

    def gap(self, vertices: np.ndarray) -> float:
        """Smallest distance between the groups (inf when a group is empty)."""
        if not len(self.first) or not len(self.second):
            return float("inf")
        return float(cKDTree(vertices[self.second]).query(vertices[self.first])[0].min())


def contact_sets(body: Body, rest: RestMesh, contact: Contact) -> ContactSets:
    """The vertex sets whose gap decides whether `contact` touches."""
    owner = rest.dominant_bone
    first = np.flatnonzero(np.isin(owner, [body.bone_index(b) for b in contact.first]))
    second = np.flatnonzero(np.isin(owner, [body.bone_index(b) for b in contact.second]))
    if len(first) and len(second):
        at_rest = cKDTree(rest.vertices[second]).query(rest.vertices[first])[0]
        first = first[at_rest >= REST_GAP]
    return ContactSets(first, second)


def sweep_to_contact(body: Body, rest: RestMesh, angles: dict[str, float],
                     contact: Contact) -> tuple[dict[str, float], bool]:
    """`angles` with the contact's motion swept until its groups touch, and whether they do
    (`angles` unchanged when they never do)."""
    sets = contact_sets(body, rest, contact)
    rows = np.concatenate([sets.first, sets.second])
    start = angles.get(contact.motion, 0.0)
    # Only the two groups' vertices are posed during the sweep, renumbered 0..len(rows).
    local = ContactSets(np.arange(len(sets.first)), len(sets.first) + np.arange(len(
        sets.second)))

    def touching(value: float) -> bool:
        moved = posed(body, rest, {**angles, contact.motion: value}, rows)
        return local.gap(moved) < TOUCH_DISTANCE

    if touching(start):
        return angles, True
    # A motion that turns several bones moves its far end that many times faster.
    step = SWEEP_STEP / len(body_motion(body, contact.motion).bones)
    steps = max(1, int(np.ceil(abs(contact.toward - start) / step)))
    previous = start
    for value in np.linspace(start, contact.toward, steps + 1)[1:]:
        if touching(float(value)):
            low, high = previous, float(value)
            for _ in range(BISECTIONS):
                middle = (low + high) / 2
                low, high = (low, middle) if touching(middle) else (middle, high)
            return {**angles, contact.motion: high}, True
        previous = float(value)
    return angles, False


@dataclass(frozen=True)
class PoseDraw:
    """One pose of an instance: its family, the motion angles (degrees), the contact tried."""

    family: str
    angles: dict[str, float]
    contact: str | None = None


def free_angles(body: Body, rng: np.random.Generator, scale: float = 1.0) -> dict[str, float]:
    """Every motion uniform in its range, the range shrunk by `scale` about zero."""
    return {m.name: float(scale * rng.uniform(m.low, m.high)) for m in body.motions}


def draw_pose(body: Body, rest: RestMesh, rng: np.random.Generator, index: int,
              contact_share: float, scale: float = 1.0) -> PoseDraw:
    """Pose `index` of an instance (0 is the rest pose); a contact pose with probability
    `contact_share` where the body has contacts."""
    if index == 0:
        return PoseDraw("rest", {})
    angles = free_angles(body, rng, scale)
    if not body.contacts or rng.random() >= contact_share:
        return PoseDraw("free", angles)
    contact = body.contacts[int(rng.integers(len(body.contacts)))]
    angles, touched = sweep_to_contact(body, rest, angles, contact)
    return PoseDraw("contact" if touched else "free", angles, contact.name)


def contact_gaps(body: Body, rest: RestMesh, vertices: np.ndarray) -> dict[str, float]:
    """Every contact's gap (metres) on posed `vertices`."""
    return {c.name: contact_sets(body, rest, c).gap(vertices) for c in body.contacts}
