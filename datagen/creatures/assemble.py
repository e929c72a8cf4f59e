"""Random creatures: a torso, a head and limbs, fused into one watertight solid.

They are a zero-shot test set for the Laplacian network, which is trained on human bodies only
(the paper tests on Mixamo characters). Some creatures get pairs of limbs that leave the torso
close together and run side by side: the case where a surface-based or point-cloud Laplacian
leaks weight across a thin gap and the volume Laplacian does not.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import trimesh
from tqdm import tqdm

from schemas import atomic_path, atomic_write_bytes

# The metadata table beside the meshes, in the columns `datagen supervise` reads.
METADATA = pa.schema([("file", pa.string()), ("subject", pa.string()), ("pose", pa.string()),
                      ("topology", pa.string()), ("pose_family", pa.string())])


@dataclass(frozen=True)
class CreatureRanges:
    """What a creature is drawn from (lengths in units of the torso's half length)."""

    limbs: tuple[int, int] = (2, 6)
    limb_length: tuple[float, float] = (0.8, 1.8)
    limb_radius: tuple[float, float] = (0.12, 0.25)
    torso_radius: tuple[float, float] = (0.35, 0.6)
    head_radius: tuple[float, float] = (0.25, 0.45)
    # Share of creatures with a pair of limbs side by side, and the gap between them.
    close_pair: float = 0.5
    close_gap: tuple[float, float] = (0.02, 0.08)


def _capsule(start: np.ndarray, end: np.ndarray, radius: float) -> trimesh.Trimesh:
    """A capsule between two points."""
    axis = end - start
    length = float(np.linalg.norm(axis))
    capsule = trimesh.creation.capsule(height=length, radius=radius, count=[24, 24])
    transform = trimesh.geometry.align_vectors([0.0, 0.0, 1.0], axis / length)
    transform[:3, 3] = (start + end) / 2
    capsule.apply_transform(transform)
    return capsule


def _limb_direction(rng: np.random.Generator) -> np.ndarray:
    """A unit direction away from the torso's long (z) axis, somewhat downwards on average."""
    azimuth = rng.uniform(0, 2 * np.pi)
    elevation = rng.uniform(-1.2, 0.6)
    return np.array([np.cos(azimuth) * np.cos(elevation), np.sin(azimuth) * np.cos(elevation),
                     np.sin(elevation)])


def creature(rng: np.random.Generator, ranges: CreatureRanges = CreatureRanges()
             ) -> tuple[trimesh.Trimesh, bool]:
    """One creature and whether it has a pair of limbs side by side."""
    torso_radius = rng.uniform(*ranges.torso_radius)
    parts = [_capsule(np.array([0.0, 0.0, -1.0]), np.array([0.0, 0.0, 1.0]), torso_radius)]
    head = rng.uniform(*ranges.head_radius)
    parts.append(trimesh.creation.icosphere(subdivisions=3, radius=head).apply_translation(
        [0.0, 0.0, 1.0 + 0.8 * head + torso_radius * 0.5]))
    close = bool(rng.random() < ranges.close_pair)
    for limb in range(int(rng.integers(ranges.limbs[0], ranges.limbs[1] + 1))):
        direction = _limb_direction(rng)
        root = np.array([0.0, 0.0, rng.uniform(-0.9, 0.7)]) + 0.5 * torso_radius * direction
        length, radius = rng.uniform(*ranges.limb_length), rng.uniform(*ranges.limb_radius)
        parts.append(_capsule(root, root + length * direction, radius))
        if close and limb == 0:
            # A twin limb beside the first, parallel to it, a small gap apart.
            side = np.cross(direction, [0.0, 0.0, 1.0])
            side /= np.linalg.norm(side)
            shift = side * (2 * radius + rng.uniform(*ranges.close_gap))
            bend = root + shift + 0.3 * length * direction
            parts.append(_capsule(root, bend, radius))
            parts.append(_capsule(bend, root + shift + length * direction, radius))
    solid = trimesh.boolean.union(parts, engine="manifold")
    return solid, close


def write_creatures(out: Path, count: int, seed: int, progress: bool = True) -> Path:
    """Write `count` creatures as `creature-NNNN.ply` under `out`, and `metadata.parquet`
    (file, subject = the creature, pose_family "limbs-close" or "free"); creature i depends
    only on (seed, i). A mesh file already there with the same content is kept."""
    if count < 1:
        raise ValueError(f"--count must be at least 1, got {count}")
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for index in tqdm(range(count), desc="creatures", unit="mesh", disable=not progress):
        mesh, close = creature(np.random.default_rng([seed, index]))
        data = mesh.export(file_type="ply", encoding="binary")
        path = out / f"creature-{index:04d}.ply"
        if not (path.exists() and path.read_bytes() == data):
            atomic_write_bytes(path, data)
        rows.append({"file": path.name, "subject": path.stem, "pose": None, "topology": None,
                     "pose_family": "limbs-close" if close else "free"})
    metadata = out / "metadata.parquet"
    with atomic_path(metadata) as partial:
        pq.write_table(pa.Table.from_pylist(rows, schema=METADATA), partial)
    return metadata
