"""One subject through anny: its rest model once, then batches of posed meshes and sweeps.

anny's forward recomputes the phenotype's rest model on every call, most of a small batch's time;
a `Subject` keeps that rest model so posing runs only kinematics and skinning.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from datagen.characters.contacts import Pair, rest_pairs, touches
from datagen.characters.poses import (
    SWEEP_STEP,
    Axes,
    PoseDraw,
    bone_rotations,
    joint_axes,
    pose_tensor,
)

SWEEP_CHUNK = 8


@dataclass(frozen=True)
class Subject:
    """What posing one subject needs: its rest model (anny's rest vertices and bone poses for its
    phenotype), joint axes and the vertex sets of each contact pair."""

    rest_model: dict[str, torch.Tensor]
    axes: Axes
    pairs: dict[tuple[str, str], Pair]


def rest_subject(model: Any, labels: np.ndarray, phenotype: dict[str, float]) -> Subject:
    """Run the rest pose once to get the subject's rest vertices, axes and contact pairs."""
    tensor = torch.tensor(
        [[phenotype[label] for label in model.phenotype_labels]], dtype=model.dtype
    )
    with torch.no_grad():
        out = model(phenotype_kwargs=tensor)
    heads = out["rest_bone_heads"][0].numpy()
    rest = out["vertices"][0].numpy()
    return Subject(out, joint_axes(model, heads), rest_pairs(rest, labels))


def posed_vertices(model: Any, subject: Subject, rotations: list[dict[str, np.ndarray]]
                   ) -> np.ndarray:
    """[B, V, 3] vertices of the subject in a batch of poses.

    Runs the two public steps anny's forward runs after the rest model (kinematics, skinning) on
    the subject's stored rest model, with bit-identical results."""
    with torch.no_grad():
        transforms, _ = model.get_bone_transforms(
            pose_tensor(model, rotations), subject.rest_model["rest_bone_poses"]
        )
        vertices = model.get_skinned_vertices(
            rest_vertices=subject.rest_model["rest_vertices"].expand(len(rotations), -1, -1),
            bone_transforms=transforms,
        )
    return vertices.numpy()


def resolve_sweep(model: Any, subject: Subject, draw: PoseDraw) -> dict[str, float]:
    """Angles of a contact pose: each swept motion stops at its first touching angle.

    The sweep runs in batched forward passes of SWEEP_CHUNK angles and ends once every swept
    motion has touched; a motion that never touches keeps the sweep's last angle."""
    start, stop = draw.sweep_range
    candidates = np.arange(start, stop - SWEEP_STEP / 2, -SWEEP_STEP)
    first_touch: dict[str, int] = {}
    for offset in range(0, len(candidates), SWEEP_CHUNK):
        chunk = candidates[offset : offset + SWEEP_CHUNK]
        vertices = posed_vertices(model, subject, [
            bone_rotations(subject.axes,
                           {**draw.angles, **dict.fromkeys(draw.sweep_motions, value)})
            for value in chunk.tolist()
        ])
        for name, pair in zip(draw.sweep_motions, draw.sweep_pairs, strict=True):
            hits = (k for k in range(len(chunk)) if touches(vertices[k], subject.pairs[pair]))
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
