"""The `characters` stage: synthetic human meshes from the anny body model, offline.

Each run draws `subjects` random body shapes and `poses` joint-limited poses per subject and writes
one binary PLY per (subject, pose) plus ``metadata.parquet`` (schema ``schemas/characters.json``).
All meshes of a run share anny's faces, so vertex i corresponds across every mesh of a topology.

Units and frame
    Vertices are anny's: metres, Z up, the character faces -Y, +X is the character's left
    (the ``.L`` bones), the origin is near the pelvis. Nothing is rescaled.

Cache
    anny builds its model data once (about 60 s and 790 MB for a topology, then under a second).
    The cache goes to ``$ANNY_CACHE_DIR`` when that is set, else ``.cache/anny`` under the current
    working directory; warp's kernel cache likewise to ``$WARP_CACHE_PATH`` or ``.cache/warp``.

Randomness
    Subject s draws its phenotype from ``numpy.random.default_rng([seed, s])`` and pose p of
    subject s draws from ``default_rng([seed, s, p])``, so a mesh depends only on (seed, s, p,
    topology): a larger run with the same seed reproduces the smaller one's meshes.

Phenotypes (every label of ``model.phenotype_labels``, uniform in the range)

    ===========  ==========  ====================================================
    label        range       meaning of the ends
    ===========  ==========  ====================================================
    gender       0 .. 1      male .. female
    age          0.5 .. 1    adolescent .. old (0 is a baby, not a character here)
    muscle       0 .. 1      minimum .. maximum muscle
    weight       0 .. 1      minimum .. maximum weight
    height       0 .. 1      minimum .. maximum height
    proportions  0 .. 1      ideal .. uncommon proportions
    ===========  ==========  ====================================================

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
        Contacts), so thin and heavy bodies both end touching rather than deeply
        interpenetrating.
    legs-crossed
        a free pose, then the legs are redrawn: the crossing leg (drawn side) takes hip flexion
        20 .. 40, hip rotation -10 .. 10, knee flexion 0 .. 25; the standing leg hip flexion
        -5 .. 5, abduction 0 .. 5, knee flexion 0 .. 10; the crossing hip's abduction is swept from
        0 down to -45 in 2.5 degree steps until the crossing leg touches the standing leg.
    free
        every motion uniform in its free range.

Contacts
    Parts are the vertices whose strongest skinning bone is an arm bone, a leg bone or a torso
    bone (spine, pelvis, clavicle, shoulder). A gap between two parts is the smallest vertex
    distance between them over the vertices of the first part that lie at least 4 cm from the
    second part in the subject's rest pose (so the armpit and the crotch, which touch at rest, do
    not count); the legs' gap is the smaller of left-to-right and right-to-left. Gaps under 1 cm
    count as touching. Each row of the metadata records the gaps.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from dataclasses import dataclass
from functools import cache
from importlib.metadata import version
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import torch
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation
from tqdm import tqdm

from schemas import atomic_path, atomic_write_bytes, table_from_rows

KIND = "characters"
METADATA_FILE = "metadata.parquet"
DEFAULT_TOPOLOGY = "anny-noeyes-notongue"
SUPPORTED_TOPOLOGIES = ("anny-noeyes-notongue", "anny-noeyes", "anny-notongue", "anny")
SIDES = ("L", "R")

PHENOTYPE_RANGES: dict[str, tuple[float, float]] = {
    "gender": (0.0, 1.0),
    "age": (0.5, 1.0),
    "muscle": (0.0, 1.0),
    "weight": (0.0, 1.0),
    "height": (0.0, 1.0),
    "proportions": (0.0, 1.0),
}

TOUCH_DISTANCE = 0.01
REST_GAP = 0.04
SWEEP_STEP = 2.5
SWEEP_CHUNK = 8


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

_ARM_PREFIXES = ("upperarm", "lowerarm", "wrist", "finger", "metacarpal")
_LEG_PREFIXES = ("upperleg", "lowerleg", "foot", "toe")
_TORSO_PREFIXES = ("spine", "pelvis", "root", "clavicle", "shoulder")
CONTACT_PAIRS: dict[str, tuple[tuple[str, str], ...]] = {
    "gap_arm_l_torso": (("arm.L", "torso"),),
    "gap_arm_r_torso": (("arm.R", "torso"),),
    "gap_legs": (("leg.L", "leg.R"), ("leg.R", "leg.L")),
}


def _configure_caches() -> None:
    """Point anny's and warp's caches at project folders; must run before anny is imported."""
    base = Path.cwd() / ".cache"
    os.environ.setdefault("ANNY_CACHE_DIR", str(base / "anny"))
    os.environ.setdefault("WARP_CACHE_PATH", str(base / "warp"))


@cache
def load_model(topology: str = DEFAULT_TOPOLOGY) -> Any:
    """The anny model of `topology`, built once per process (the first build ever takes ~60 s)."""
    if topology not in SUPPORTED_TOPOLOGIES:
        raise ValueError(
            f"unsupported topology {topology!r}: use one of {', '.join(SUPPORTED_TOPOLOGIES)}"
        )
    _configure_caches()
    import warp

    warp.config.log_level = warp.LOG_WARNING  # its start-up banner would garble the progress bar
    import anny
    import anny.paths

    anny.paths.set_anny_cache_path(os.environ["ANNY_CACHE_DIR"])
    model = anny.Anny(topology=topology)
    unknown = set(model.phenotype_labels) - set(PHENOTYPE_RANGES)
    if unknown:
        raise ValueError(
            f"anny {version('anny')} has phenotype labels {sorted(unknown)} without a range in "
            "datagen.characters.PHENOTYPE_RANGES; add them there"
        )
    return model


def draw_phenotype(model: Any, seed: int, subject: int) -> dict[str, float]:
    """Subject `subject`'s phenotype: every label uniform in its PHENOTYPE_RANGES range."""
    rng = np.random.default_rng([seed, subject])
    return {
        label: float(rng.uniform(*PHENOTYPE_RANGES[label])) for label in model.phenotype_labels
    }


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


@dataclass(frozen=True)
class Subject:
    """What posing one subject needs: its rest model (anny's rest vertices and bone poses for its
    phenotype), joint axes and the vertex sets of each contact pair (`_contact_pair`)."""

    phenotype: dict[str, float]
    rest_model: dict[str, torch.Tensor]
    rest_vertices: np.ndarray
    axes: dict[tuple[str, str], np.ndarray]
    pairs: dict[tuple[str, str], tuple[np.ndarray, np.ndarray]]


def _rest_subject(model: Any, labels: np.ndarray, phenotype: dict[str, float]) -> Subject:
    """Run the rest pose once to get the subject's rest vertices, axes and contact pairs."""
    tensor = torch.tensor(
        [[phenotype[label] for label in model.phenotype_labels]], dtype=model.dtype
    )
    with torch.no_grad():
        out = model(phenotype_kwargs=tensor)
    heads = out["rest_bone_heads"][0].numpy()
    rest = out["vertices"][0].numpy()
    axes = {key: axis for side in SIDES for key, axis in _arm_axes(model, heads, side).items()}
    pairs = {
        pair: _contact_pair(rest, labels, *pair)
        for column_pairs in CONTACT_PAIRS.values()
        for pair in column_pairs
    }
    return Subject(phenotype, out, rest, axes, pairs)


def _arm_axes(model: Any, heads: np.ndarray, side: str) -> dict[tuple[str, str], np.ndarray]:
    """The rest-pose shoulder twist axis (shoulder to elbow) and elbow hinge axis (upper arm x
    forearm) of one side."""
    shoulder, elbow, wrist = (
        heads[model.bone_labels.index(f"{name}.{side}")]
        for name in ("upperarm01", "lowerarm01", "wrist")
    )
    twist = elbow - shoulder
    hinge = np.cross(elbow - shoulder, wrist - elbow)
    return {
        (f"upperarm01.{side}", "twist"): twist / np.linalg.norm(twist),
        (f"lowerarm01.{side}", "hinge"): hinge / np.linalg.norm(hinge),
    }


def _axis_vector(subject: Subject, bone: str, axis: str) -> np.ndarray:
    """The unit rotation axis of a motion on `bone`."""
    if axis in ("twist", "hinge"):
        return subject.axes[(bone, axis)]
    return np.eye(3)["xyz".index(axis)]


def bone_rotations(subject: Subject, angles: dict[str, float]) -> dict[str, np.ndarray]:
    """Per-bone rotation vectors (radians, local-ref frame) for anatomical `angles` (degrees)."""
    steps = [
        (bone, np.deg2rad(motion.sign * angles[motion.name])
         * _axis_vector(subject, bone, motion.axis))
        for motion in MOTIONS
        for bone in motion.bones
    ]
    matrices = Rotation.from_rotvec(np.array([rotvec for _, rotvec in steps])).as_matrix()
    composed: dict[str, np.ndarray] = {}
    for (bone, _), matrix in zip(steps, matrices, strict=True):
        composed[bone] = composed[bone] @ matrix if bone in composed else matrix
    rotvecs = Rotation.from_matrix(np.stack(list(composed.values()))).as_rotvec()
    return dict(zip(composed, rotvecs, strict=True))


def _pose_tensor(model: Any, rotations: list[dict[str, np.ndarray]]) -> torch.Tensor:
    """The [B, bones, 4, 4] pose_parameters tensor for per-bone rotation vectors."""
    poses = np.tile(np.eye(4), (len(rotations), len(model.bone_labels), 1, 1))
    batch, bones = np.array(
        [(b, model.bone_labels.index(bone)) for b, pose in enumerate(rotations) for bone in pose]
    ).T
    rotvecs = np.array([rotvec for pose in rotations for rotvec in pose.values()])
    poses[batch, bones, :3, :3] = Rotation.from_rotvec(rotvecs).as_matrix()
    return torch.from_numpy(poses).to(model.dtype)


def _posed_vertices(model: Any, subject: Subject, rotations: list[dict[str, np.ndarray]]
                    ) -> np.ndarray:
    """[B, V, 3] vertices of the subject in a batch of poses.

    anny's forward recomputes the phenotype's rest model on every call, most of a small batch's
    time; this runs the two public steps forward runs after it (kinematics, skinning) on the
    subject's stored rest model, with bit-identical results."""
    with torch.no_grad():
        transforms, _ = model.get_bone_transforms(
            _pose_tensor(model, rotations), subject.rest_model["rest_bone_poses"]
        )
        vertices = model.get_skinned_vertices(
            rest_vertices=subject.rest_model["rest_vertices"].expand(len(rotations), -1, -1),
            bone_transforms=transforms,
        )
    return vertices.numpy()


@cache
def part_labels(topology: str = DEFAULT_TOPOLOGY) -> np.ndarray:
    """Per-vertex part name (``arm.L``, ``leg.R``, ``torso``, ``other``) from the strongest
    skinning bone."""
    model = load_model(topology)
    weights = model.vertex_bone_weights.numpy()
    bones = model.vertex_bone_indices.numpy()[np.arange(len(weights)), weights.argmax(axis=1)]
    names = np.asarray(model.bone_labels, dtype=object)[bones]

    def part(name: str) -> str:
        if name.startswith(_ARM_PREFIXES):
            return f"arm.{name[-1]}"
        if name.startswith(_LEG_PREFIXES):
            return f"leg.{name[-1]}"
        return "torso" if name.startswith(_TORSO_PREFIXES) else "other"

    return np.array([part(name) for name in names])


def _contact_pair(rest: np.ndarray, labels: np.ndarray, first: str, second: str
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the `first` vertices at least REST_GAP from `second` at rest, and of `second`."""
    a = np.flatnonzero(labels == first)
    b = np.flatnonzero(labels == second)
    distance = cKDTree(rest[b]).query(rest[a])[0]
    return a[distance >= REST_GAP], b


def _gap(vertices: np.ndarray, pair: tuple[np.ndarray, np.ndarray]) -> float:
    """Smallest distance between the two index sets of `pair` on `vertices`."""
    a, b = pair
    return float(cKDTree(vertices[b]).query(vertices[a])[0].min())


def _touches(vertices: np.ndarray, pair: tuple[np.ndarray, np.ndarray]) -> bool:
    """Whether the pair's gap is under TOUCH_DISTANCE (a bounded query: far points stop early)."""
    a, b = pair
    distance = cKDTree(vertices[b]).query(vertices[a], distance_upper_bound=TOUCH_DISTANCE)[0]
    return bool(np.isfinite(distance).any())


def _gaps(subject: Subject, vertices: np.ndarray) -> dict[str, float]:
    """The CONTACT_PAIRS gap columns of one posed mesh of `subject`."""
    return {
        column: min(_gap(vertices, subject.pairs[pair]) for pair in pairs)
        for column, pairs in CONTACT_PAIRS.items()
    }


def pose_contacts(rest_vertices: np.ndarray, posed_vertices: np.ndarray,
                  topology: str = DEFAULT_TOPOLOGY) -> dict[str, float]:
    """Contact gaps (metres) of a posed mesh against its subject's rest mesh.

    Returns, per CONTACT_PAIRS column, the smallest vertex distance between its part pairs, over
    the vertices of the first part that are at least REST_GAP from the second at rest; a gap under
    TOUCH_DISTANCE means the parts touch (the hard case of legs crossing, arms on the body).
    """
    labels = part_labels(topology)
    return {
        column: min(
            _gap(posed_vertices, _contact_pair(rest_vertices, labels, *pair)) for pair in pairs
        )
        for column, pairs in CONTACT_PAIRS.items()
    }


def _resolve_sweep(model: Any, subject: Subject, draw: PoseDraw) -> dict[str, float]:
    """Angles of a contact pose: each swept motion stops at its first touching angle.

    The sweep runs in batched forward passes of SWEEP_CHUNK angles and ends once every swept
    motion has touched; a motion that never touches keeps the sweep's last angle."""
    start, stop = draw.sweep_range
    candidates = np.arange(start, stop - SWEEP_STEP / 2, -SWEEP_STEP)
    first_touch: dict[str, int] = {}
    for offset in range(0, len(candidates), SWEEP_CHUNK):
        chunk = candidates[offset : offset + SWEEP_CHUNK]
        vertices = _posed_vertices(model, subject, [
            bone_rotations(subject, {**draw.angles, **dict.fromkeys(draw.sweep_motions, value)})
            for value in chunk.tolist()
        ])
        for name, pair in zip(draw.sweep_motions, draw.sweep_pairs, strict=True):
            hits = (k for k in range(len(chunk)) if _touches(vertices[k], subject.pairs[pair]))
            hit = next(hits, None) if name not in first_touch else None
            if hit is not None:
                first_touch[name] = offset + hit
        if len(first_touch) == len(draw.sweep_motions):
            break
    last = len(candidates) - 1
    return {
        **draw.angles,
        **{name: float(candidates[first_touch.get(name, last)]) for name in draw.sweep_motions},
    }


def _ply_bytes(vertices: np.ndarray, faces: np.ndarray) -> bytes:
    """Binary little-endian PLY of one mesh, vertex order kept (no merging or reordering)."""
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
    return mesh.export(file_type="ply", encoding="binary", vertex_normal=False)


def _store_mesh(path: Path, data: bytes) -> None:
    """Write a mesh unless an identical file is there already (a rerun skips it).

    A different file at `path` came from another run (seed, topology or anny version): refuse to
    mix runs rather than overwrite or keep it silently."""
    if path.exists():
        if path.read_bytes() != data:
            raise ValueError(
                f"{path} exists but differs from what this run makes (another seed, topology or "
                "anny version wrote it): use a fresh --out folder or delete that one"
            )
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, data)


def _subject_rows(model: Any, labels: np.ndarray, faces: np.ndarray, watertight: bool,
                  seed: int, subject_index: int, poses: int, topology: str
                  ) -> Iterator[tuple[Path, bytes, dict[str, Any]]]:
    """The (relative path, PLY bytes, metadata row) of every pose of one subject."""
    phenotype = draw_phenotype(model, seed, subject_index)
    subject = _rest_subject(model, labels, phenotype)
    draws = [draw_pose(seed, subject_index, p) for p in range(poses)]
    angles = [
        _resolve_sweep(model, subject, draw) if draw.sweep_motions else draw.angles
        for draw in draws
    ]
    rotations = [bone_rotations(subject, pose_angles) for pose_angles in angles]
    vertices = _posed_vertices(model, subject, rotations)
    subject_id = f"subject-{subject_index:04d}"
    for p, draw in enumerate(draws):
        pose_id = f"pose-{p:02d}"
        relative = Path(subject_id) / f"{pose_id}.ply"
        row = {
            "file": relative.as_posix(),
            "subject": subject_id,
            "pose": pose_id,
            "seed": seed,
            "topology": topology,
            "pose_family": draw.family,
            "phenotype": json.dumps(phenotype),
            "pose_angles": json.dumps(angles[p]),
            "pose_parameters": json.dumps(
                {bone: rotvec.tolist() for bone, rotvec in rotations[p].items()}
            ),
            "n_vertices": len(vertices[p]),
            "n_faces": len(faces),
            "watertight": watertight,
            **_gaps(subject, vertices[p]),
            "anny_version": version("anny"),
        }
        yield relative, _ply_bytes(vertices[p], faces), row


def _is_single_watertight_piece(vertices: np.ndarray, faces: np.ndarray) -> bool:
    """Whether the topology is one closed, consistently wound piece (the same for every pose)."""
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
    return bool(mesh.is_watertight and mesh.is_winding_consistent and mesh.body_count == 1)


def write_characters(out: Path, subjects: int, poses: int, seed: int,
                     topology: str = DEFAULT_TOPOLOGY, progress: bool = True) -> Path:
    """Write `subjects` x `poses` character meshes and their metadata table under `out`.

    Meshes go to ``out/subject-SSSS/pose-PP.ply`` (binary PLY, metres, Z up), each written to a
    temporary name and renamed, so a killed run leaves no partial mesh; a rerun with the same
    arguments leaves identical existing meshes untouched. Returns the path of
    ``out/metadata.parquet`` (schema ``characters``), written last and atomically.
    """
    if subjects < 1 or poses < 1:
        raise ValueError(f"subjects and poses must be at least 1, got {subjects} and {poses}")
    if seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed}")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file; give a folder for the meshes")
    model = load_model(topology)
    labels = part_labels(topology)
    faces = model.faces.numpy()
    watertight = _is_single_watertight_piece(model.template_vertices.numpy(), faces)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    with tqdm(total=subjects * poses, desc="characters", unit="mesh", disable=not progress) as bar:
        for s in range(subjects):
            for relative, data, row in _subject_rows(
                model, labels, faces, watertight, seed, s, poses, topology
            ):
                _store_mesh(out / relative, data)
                rows.append(row)
                bar.update()
    metadata = out / METADATA_FILE
    with atomic_path(metadata) as partial:
        pq.write_table(table_from_rows(rows, KIND), partial)
    return metadata
