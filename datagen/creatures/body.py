"""A creature before meshing: bones, the solid parts each bone carries, its joint motions and
the contacts its poses can reach.

Bones form a tree. A bone turns about its pivot (a rest-pose point) and carries its children.
A motion rotates one or more bones about a rest-frame axis by the same angle (a serpent's curl
bends every segment at once); a contact names a motion that is swept toward `toward` degrees
until two groups of bones touch (see `datagen.creatures.posing`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import manifold3d as m3
import numpy as np

from datagen.creatures.shapes import capsule


@dataclass(frozen=True)
class Bone:
    """A rigid piece of the skeleton: its parent's index (-1 for the root) and its pivot."""

    name: str
    parent: int
    pivot: tuple[float, float, float]


@dataclass(frozen=True)
class Motion:
    """A rotation of `bones` about `axis` (rest frame) by one angle in [low, high] degrees."""

    name: str
    bones: tuple[str, ...]
    axis: tuple[float, float, float]
    low: float
    high: float


@dataclass(frozen=True)
class Contact:
    """Sweep `motion` toward `toward` degrees until bones `first` touch bones `second`."""

    name: str
    motion: str
    toward: float
    first: tuple[str, ...]
    second: tuple[str, ...]


@dataclass(frozen=True, eq=False)
class Body:
    """Everything meshing and posing need: bones, parts (bone index, solid), motions,
    contacts, and whether the seams between parts are smoothed (not on hard-edged figures)."""

    bones: tuple[Bone, ...]
    parts: tuple[tuple[int, m3.Manifold], ...]
    motions: tuple[Motion, ...]
    contacts: tuple[Contact, ...]
    smooth_seams: bool = True

    def bone_index(self, name: str) -> int:
        """Index of the bone called `name`."""
        for index, bone in enumerate(self.bones):
            if bone.name == name:
                return index
        raise KeyError(f"no bone named {name!r}")


@dataclass
class BodyBuilder:
    """Collects bones, parts, motions and contacts; `build` checks and freezes them."""

    bones: list[Bone] = field(default_factory=list)
    parts: list[tuple[int, m3.Manifold]] = field(default_factory=list)
    motions: list[Motion] = field(default_factory=list)
    contacts: list[Contact] = field(default_factory=list)

    def bone(self, name: str, parent: str | None, pivot: np.ndarray | tuple) -> str:
        """Add a bone turning about `pivot`, carried by `parent` (None: the root)."""
        if any(b.name == name for b in self.bones):
            raise ValueError(f"bone {name!r} is defined twice")
        index = -1 if parent is None else [b.name for b in self.bones].index(parent)
        self.bones.append(Bone(name, index, tuple(float(v) for v in pivot)))
        return name

    def part(self, bone: str, solid: m3.Manifold) -> None:
        """Add a solid carried by `bone`."""
        self.parts.append(([b.name for b in self.bones].index(bone), solid))

    def motion(self, name: str, bones: str | tuple[str, ...], axis: np.ndarray | tuple,
               low: float, high: float) -> str:
        """Add a motion of one bone (a name) or several (a tuple), angles in degrees."""
        unit = np.asarray(axis, dtype=np.float64)
        unit = unit / np.linalg.norm(unit)
        members = (bones,) if isinstance(bones, str) else tuple(bones)
        self.motions.append(Motion(name, members, tuple(float(v) for v in unit), float(low),
                                   float(high)))
        return name

    def contact(self, name: str, motion: str, toward: float, first: tuple[str, ...],
                second: tuple[str, ...]) -> None:
        """Add a contact: `motion` swept toward `toward` degrees until `first` meets `second`."""
        self.contacts.append(Contact(name, motion, float(toward), first, second))

    def chain(self, name: str, parent: str | None, points: np.ndarray,
              radii: np.ndarray) -> list[str]:
        """A limb: bone `name.i` turns about points[i] and carries the (tapered) capsule from
        points[i] to points[i + 1]; returns the bone names, root first."""
        names: list[str] = []
        for i in range(len(points) - 1):
            bone = self.bone(f"{name}.{i}", names[-1] if names else parent, points[i])
            self.part(bone, capsule(points[i], points[i + 1], float(radii[i]),
                                    float(radii[i + 1])))
            names.append(bone)
        return names

    def build(self, smooth_seams: bool = True) -> Body:
        """The frozen body; fails on a motion or contact that names an unknown bone."""
        names = {b.name for b in self.bones}
        for motion in self.motions:
            if not set(motion.bones) <= names:
                raise ValueError(f"motion {motion.name} names an unknown bone")
        for contact in self.contacts:
            if not set(contact.first + contact.second) <= names or contact.motion not in {
                    m.name for m in self.motions}:
                raise ValueError(f"contact {contact.name} names an unknown bone or motion")
        return Body(tuple(self.bones), tuple(self.parts), tuple(self.motions),
                    tuple(self.contacts), smooth_seams)
