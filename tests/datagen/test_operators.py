"""`check_pieces`: a tet mesh cut into more pieces than its surface has bodies is refused."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import trimesh

from datagen.geometry import (
    InputError,
    check_pieces,
    piece_labels,
    signed_volumes,
    volume_operators,
)


def cube_tets(offset: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The unit cube at x = offset as 6 positively oriented tets (one per axis order)."""
    vertices = np.array(list(itertools.product([0.0, 1.0], repeat=3))) + [offset, 0, 0]
    # Each tet walks from corner 0 to corner 7 adding the bits of x, y, z (4, 2, 1) in one order.
    tets = np.array([np.cumsum((0, *order)) for order in itertools.permutations((4, 2, 1))])
    flip = signed_volumes(vertices, tets) < 0
    tets[flip] = tets[flip][:, [1, 0, 2, 3]]
    return vertices, tets


def two_cubes(gap: float) -> tuple[np.ndarray, np.ndarray]:
    first, second = cube_tets(), cube_tets(1.0 + gap)
    return np.vstack([first[0], second[0]]), np.vstack([first[1], second[1] + 8])


def test_piece_labels_follow_shared_vertices() -> None:
    vertices, tets = two_cubes(gap=0.5)
    labels = piece_labels(len(vertices), tets)
    assert len(np.unique(labels)) == 2 and (labels[:8] == labels[0]).all()
    assert len(np.unique(piece_labels(5, np.array([[0, 1, 2]])))) == 3  # 3 and 4 alone


def test_a_cut_body_is_refused_and_separate_bodies_are_kept() -> None:
    vertices, tets = two_cubes(gap=0.5)
    L = volume_operators(vertices, tets).L
    one_body = trimesh.creation.box((2.5, 1.0, 1.0))
    with pytest.raises(InputError, match="in 2 pieces where the surface has 1"):
        check_pieces(L, len(one_body.vertices), np.asarray(one_body.faces))
    apart = trimesh.creation.box()
    apart.apply_translation([1.5, 0, 0])
    bodies = trimesh.util.concatenate([trimesh.creation.box(), apart])
    check_pieces(L, len(bodies.vertices), np.asarray(bodies.faces))
    vertices, tets = cube_tets()
    check_pieces(volume_operators(vertices, tets).L, len(one_body.vertices),
                 np.asarray(one_body.faces))
