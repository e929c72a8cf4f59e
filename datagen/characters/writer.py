"""The `characters` stage: synthetic human meshes from the anny body model, offline.

Each run draws `subjects` random body shapes and `poses` joint-limited poses per subject and writes
one binary PLY per (subject, pose) plus ``metadata.parquet`` (schema ``schemas/characters.json``).
All meshes of a run share anny's faces, so vertex i corresponds across every mesh of a topology.
Units, frame, cache and phenotypes are in `datagen.characters.model`, poses and their families in
`datagen.characters.poses`, the contact gaps each row records in `datagen.characters.contacts`.

Randomness
    Subject s draws its phenotype from ``numpy.random.default_rng([seed, s])`` and pose p of
    subject s draws from ``default_rng([seed, s, p])``, so a mesh depends only on (seed, s, p,
    topology): a larger run with the same seed reproduces the smaller one's meshes.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Iterator
from importlib.metadata import version
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from tqdm import tqdm

from datagen.characters.contacts import gaps
from datagen.characters.model import DEFAULT_TOPOLOGY, draw_phenotype, load_model, part_labels
from datagen.characters.poses import bone_rotations, draw_pose
from datagen.characters.subject import posed_vertices, resolve_sweep, rest_subject
from schemas import table_from_rows
from schemas.engines import Engine, LocalEngine, report_progress
from schemas.storage import Storage

KIND = "characters"
METADATA_FILE = "metadata.parquet"


def _ply_bytes(vertices: np.ndarray, faces: np.ndarray) -> bytes:
    """Binary little-endian PLY of one mesh, vertex order kept (no merging or reordering)."""
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
    return mesh.export(file_type="ply", encoding="binary", vertex_normal=False)


def _store_mesh(out: Storage, relative: str, data: bytes) -> None:
    """Write a mesh unless an identical file is there already (a rerun skips it).

    A different file at `relative` came from another run (seed, topology or anny version):
    refuse to mix runs rather than overwrite or keep it silently."""
    if out.exists(relative):
        if out.read_bytes(relative) != data:
            raise ValueError(
                f"{out.path(relative)} exists but differs from what this run makes (another "
                "seed, topology or anny version wrote it): use a fresh --out folder or delete "
                "that one"
            )
        return
    out.makedirs(relative.rsplit("/", 1)[0])
    out.write_bytes(data, relative)


def _subject_rows(model: Any, labels: np.ndarray, faces: np.ndarray, watertight: bool,
                  seed: int, subject_index: int, poses: int, topology: str
                  ) -> Iterator[tuple[Path, bytes, dict[str, Any]]]:
    """The (relative path, PLY bytes, metadata row) of every pose of one subject."""
    phenotype = draw_phenotype(model, seed, subject_index)
    subject = rest_subject(model, labels, phenotype)
    draws = [draw_pose(seed, subject_index, p) for p in range(poses)]
    angles = [
        resolve_sweep(model, subject, draw) if draw.sweep_motions else draw.angles
        for draw in draws
    ]
    rotations = [bone_rotations(subject.axes, pose_angles) for pose_angles in angles]
    vertices = posed_vertices(model, subject, rotations)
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
            **gaps(subject.pairs, vertices[p]),
            "anny_version": version("anny"),
        }
        yield relative, _ply_bytes(vertices[p], faces), row


def _is_single_watertight_piece(vertices: np.ndarray, faces: np.ndarray) -> bool:
    """Whether the topology is one closed, consistently wound piece (the same for every pose)."""
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
    return bool(mesh.is_watertight and mesh.is_winding_consistent and mesh.body_count == 1)


def _write_subject(subject_index: int, out: Storage, poses: int, seed: int,
                   topology: str) -> list[dict[str, Any]]:
    """Write every pose of one subject under `out`; returns their metadata rows (the task an
    engine runs, in-process or in a worker)."""
    model = load_model(topology)
    labels = part_labels(topology)
    faces = model.faces.numpy()
    watertight = _is_single_watertight_piece(model.template_vertices.numpy(), faces)
    rows = []
    for relative, data, row in _subject_rows(
        model, labels, faces, watertight, seed, subject_index, poses, topology
    ):
        _store_mesh(out, relative.as_posix(), data)
        rows.append(row)
    report_progress(1)
    return rows


def write_characters(out: str | Path, subjects: int, poses: int, seed: int,
                     topology: str = DEFAULT_TOPOLOGY, progress: bool = True,
                     engine: Engine | None = None) -> str:
    """Write `subjects` x `poses` character meshes and their metadata table under `out`, one
    subject per task of `engine` (default: in-process).

    `out` is a folder or a `pyarrow.fs` URI. Meshes go to ``out/subject-SSSS/pose-PP.ply``
    (binary PLY, metres, Z up), each written whole (a temporary name renamed, locally), so a
    killed run leaves no partial mesh; a rerun with the same arguments leaves identical existing
    meshes untouched. Returns the path of ``out/metadata.parquet`` (schema ``characters``),
    written last and whole.
    """
    if subjects < 1 or poses < 1:
        raise ValueError(f"subjects and poses must be at least 1, got {subjects} and {poses}")
    if seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed}")
    store = Storage(out)
    if store.exists() and not store.is_dir():
        raise ValueError(f"--out {out} is a file; give a folder for the meshes")
    load_model(topology)  # a missing or broken model fails here, once, not in every task
    store.makedirs()
    engine = engine or LocalEngine()
    per_subject: list[list[dict[str, Any]]] = [[] for _ in range(subjects)]
    work = functools.partial(_write_subject, out=store, poses=poses, seed=seed,
                             topology=topology)
    with tqdm(total=subjects, desc="characters", unit="subject", disable=not progress) as bar:
        for outcome in engine.map(work, range(subjects), bar.update):
            if outcome.error is not None:
                raise RuntimeError(f"subject {outcome.index} was lost: {outcome.error}; rerun "
                                   "to resume (written meshes are kept)")
            per_subject[outcome.index] = outcome.value
            if not engine.live_progress:
                bar.update()
    rows = [row for subject_rows in per_subject for row in subject_rows]
    store.write_table(table_from_rows(rows, KIND), METADATA_FILE)
    return store.path(METADATA_FILE)
