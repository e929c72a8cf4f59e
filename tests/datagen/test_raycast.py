"""Peeled depth layers against analytic scenes: two spheres one behind the other, and a torus
seen edge-on, under both camera models."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from datagen.geometry.cameras import Camera, look_at, orthographic_K, perspective_K
from datagen.geometry.raycast import peel, pixel_rays

SIZE = 64
DISTANCE = 6.0


def _camera(projection: str) -> Camera:
    """A camera on the -y axis looking at the origin, z up, spanning +-1.5 at the origin."""
    world_to_camera = look_at(np.array([0.0, -DISTANCE, 0.0]), np.zeros(3),
                              np.array([0.0, 0.0, 1.0]))
    if projection == "orthographic":
        return Camera("orthographic", SIZE, SIZE, orthographic_K(1.5, SIZE, SIZE),
                      world_to_camera, 1.0, 12.0, -90.0, 0.0, DISTANCE, 1.0, np.zeros(3),
                      half_height=1.5)
    fov = float(np.degrees(2 * np.arctan(1.5 / DISTANCE)))
    return Camera("perspective", SIZE, SIZE, perspective_K(fov, SIZE, SIZE), world_to_camera,
                  1.0, 12.0, -90.0, 0.0, DISTANCE, 1.0, np.zeros(3), fov_deg=fov)


@pytest.mark.parametrize("projection", ["orthographic", "perspective"])
def test_two_spheres_in_a_row_give_four_hits_at_their_depths(projection: str) -> None:
    near, far = (trimesh.creation.icosphere(6, 0.5) for _ in range(2))
    far.apply_translation([0.0, 2.0, 0.0])
    scene = trimesh.util.concatenate([near, far])
    layers = peel(scene.vertices, scene.faces, _camera(projection), 4)
    camera = _camera(projection)
    centre = SIZE // 2
    depths = layers.depth[:, centre, centre]
    assert layers.hits[centre, centre] == 4
    # The analytic crossings of that pixel's ray with both spheres, as z-depths.
    origins, directions = pixel_rays(camera)
    origin, direction = origins[centre * SIZE + centre], directions[centre * SIZE + centre]
    expected = []
    for middle in (np.zeros(3), np.array([0.0, 2.0, 0.0])):
        offset = origin - middle
        b, c = offset @ direction, offset @ offset - 0.25
        root = np.sqrt(b * b - c)
        expected += [-b - root, -b + root]
    along = (direction @ camera.rotation.T)[2]
    assert np.abs(depths - np.array(expected) * along).max() < 1e-3
    assert (np.diff(depths) > 0).all()
    assert set(np.unique(layers.hits)) <= {0, 2, 4}
    # Off the spheres: no hit, depth 0, face -1.
    assert layers.hits[0, 0] == 0 and (layers.depth[:, 0, 0] == 0).all()
    assert (layers.face[:, 0, 0] == -1).all()
    # Hits are points of the mesh: the barycentric blend of the hit triangle's corners.
    k, row, col = 2, centre, centre
    corners = scene.vertices[scene.faces[layers.face[k, row, col]]]
    point = layers.barycentric[k, row, col] @ corners
    assert abs(point[1] - 1.5) < 2e-3


def test_a_torus_edge_on_is_crossed_four_times_through_both_tubes() -> None:
    """A torus (radii 1 and 0.25) in the x-y plane seen along -y from the side: rays through
    the tubes' centre line cross 4 surfaces, rays above the tubes none, and the hit counts
    are even (a closed surface)."""
    torus = trimesh.creation.torus(1.0, 0.25, major_sections=128, minor_sections=64)
    camera = _camera("orthographic")
    layers = peel(torus.vertices, torus.faces, camera, 4)
    scale = camera.K[0, 0]
    centre = (SIZE - 1) / 2.0
    row = int(round(centre))
    x = (np.arange(SIZE) - centre) / scale
    inner = np.abs(x) < 0.7
    outer = (np.abs(x) > 0.8) & (np.abs(x) < 1.2)
    counts = layers.hits[row]
    # Through the hole (|x| < 0.75) the ray crosses both tubes: 4; through one tube only
    # (|x| within 0.75..1.25 of a tube's extent): 2.
    assert (counts[inner] == 4).all()
    assert (counts[outer] == 2).all()
    above = int(round(centre - 0.4 * scale))
    assert (layers.hits[above] == 0).all()
    assert (layers.hits % 2 == 0).all()
    # At x = 0 the near tube spans y in [-1.25, -0.75], the far one [0.75, 1.25].
    middle = layers.depth[:, row, int(np.argmin(np.abs(x)))]
    expected = DISTANCE + np.array([-1.25, -0.75, 0.75, 1.25])
    assert np.abs(middle - expected).max() < 0.01


def test_more_crossings_than_layers_are_counted_but_not_kept() -> None:
    spheres = [trimesh.creation.icosphere(4, 0.3) for _ in range(3)]
    for i, sphere in enumerate(spheres):
        sphere.apply_translation([0.0, float(i), 0.0])
    scene = trimesh.util.concatenate(spheres)
    layers = peel(scene.vertices, scene.faces, _camera("orthographic"), 4)
    centre = SIZE // 2
    assert layers.hits[centre, centre] == 6
    assert layers.depth.shape == (4, SIZE, SIZE)
    assert (layers.face[:, centre, centre] >= 0).all()
