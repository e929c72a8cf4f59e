"""Every shape family makes single closed solids over a seeded sweep of its parameters, with
vertex correspondence across poses and touching limbs common; its meshes tetrahedralize."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import igl
import numpy as np
import pytest
import trimesh

from datagen.creatures.families.capsules import CapsuleParams, build
from datagen.creatures.instance import MAX_BURIED, make_instance
from datagen.creatures.params import draw_params
from datagen.creatures.registry import FAMILIES
from datagen.creatures.rest import rest_mesh
from datagen.geometry.tetwild import PRESETS, signed_volumes, tetrahedralize
from schemas.conventions import TOUCH_DISTANCE, keyed_rng, to_unit_sphere

# The sweep: instances 0-2 of each family, three poses each (rest, then two drawn poses).
INSTANCES = 3
POSES = 3


@pytest.fixture(scope="module")
def sweep() -> dict[str, list]:
    """Every family's sweep instances, made once for the module."""
    return {name: [make_instance(family, i, POSES, seed=7) for i in range(INSTANCES)]
            for name, family in FAMILIES.items()}


@pytest.mark.parametrize("name", list(FAMILIES))
def test_every_pose_is_one_closed_solid(sweep: dict[str, list], name: str) -> None:
    for instance in sweep[name]:
        for pose in instance.poses:
            report = pose.report
            assert report.watertight and report.bodies == 1 and report.volume > 0, name
            assert report.buried_fraction <= MAX_BURIED, (instance.subject, pose.draw)
            assert np.isfinite(pose.vertices).all()


@pytest.mark.parametrize("name", list(FAMILIES))
def test_poses_of_an_instance_correspond_vertex_for_vertex(sweep: dict[str, list],
                                                           name: str) -> None:
    for instance in sweep[name]:
        rest, *others = instance.poses
        assert np.array_equal(rest.vertices, instance.rest.vertices)
        for pose in others:
            assert pose.vertices.shape == rest.vertices.shape
            # Skinning moves the shape but keeps its size: the same faces enclose about the
            # same volume in every pose.
            assert pose.report.volume == pytest.approx(rest.report.volume, rel=0.15)
        assert any(not np.allclose(p.vertices, rest.vertices) for p in others)


@pytest.mark.parametrize("name", [n for n, f in FAMILIES.items() if f.name != "capsules"])
def test_drawn_parameters_stay_in_their_ranges(name: str) -> None:
    params_class = FAMILIES[name].params
    for i in range(5):
        params = draw_params(params_class, keyed_rng(3, name, str(i)))
        for field in dataclasses.fields(params_class):
            low, high = field.metadata["range"]
            assert low <= getattr(params, field.name) <= high, field.name


def test_limbs_touching_is_common(sweep: dict[str, list]) -> None:
    drawn = [pose for instances in sweep.values() for instance in instances
             for pose in instance.poses[1:]]
    touching = [pose for pose in drawn if pose.gaps and min(pose.gaps.values()) < TOUCH_DISTANCE]
    assert len(touching) >= 0.3 * len(drawn)
    assert {pose.draw.family for pose in drawn} == {"free", "contact"}


def test_the_same_seed_makes_the_same_instance_and_another_seed_another() -> None:
    family = FAMILIES["quadrupeds"]
    first, again = (make_instance(family, 1, 2, seed=5) for _ in range(2))
    other = make_instance(family, 1, 2, seed=6)
    for a, b in zip(first.poses, again.poses, strict=True):
        assert np.array_equal(a.vertices, b.vertices)
    assert first.params == again.params != other.params


def test_twin_limbs_leave_a_thin_gap() -> None:
    # A twin runs beside the first limb: stepping outward from some surface points re-enters
    # the solid within the gap (0.13 torso half-lengths = 3.9 cm).
    params = CapsuleParams(0.45, 0.35, ((0.0, -0.5, 0.0, 1.5, 0.18),
                                        (3.0, -0.5, 0.0, 1.2, 0.18)), twin_gap=0.13)
    rest = rest_mesh(build(params), FAMILIES["capsules"].edge, FAMILIES["capsules"].blend)
    mesh = trimesh.Trimesh(rest.vertices, rest.faces, process=False)
    assert mesh.is_watertight and mesh.body_count == 1
    surface, faces = trimesh.sample.sample_surface(mesh, 20000, seed=0)
    outward = mesh.face_normals[faces][::40]
    steps = np.linspace(0.002, 0.06, 12)
    probes = surface[::40, None, :] + outward[:, None, :] * steps[None, :, None]
    inside = igl.fast_winding_number(rest.vertices, rest.faces.astype(np.int64),
                                     probes.reshape(-1, 3)).reshape(len(outward), -1) > 0.5
    assert ((~inside[:, :2]).all(axis=1) & inside[:, 2:].any(axis=1)).any()
    assert dataclasses.asdict(params)["twin_gap"] == 0.13


@pytest.mark.slow
@pytest.mark.parametrize("name", list(FAMILIES))
def test_a_posed_mesh_of_every_family_tetrahedralizes(name: str, tmp_path: Path) -> None:
    # Measured with the fast preset on a loaded 2-core machine: 10-64 s per family.
    instance = make_instance(FAMILIES[name], 0, 2, seed=0)
    vertices, _, _ = to_unit_sphere(instance.poses[1].vertices)
    tet = tetrahedralize(vertices, instance.rest.faces, PRESETS["fast"], tmp_path,
                         timeout=300.0, threads=0)
    assert len(tet.tets) > 100
    assert signed_volumes(tet.vertices, tet.tets).min() > 0
    surface = trimesh.Trimesh(vertices, instance.rest.faces, process=False)
    assert signed_volumes(tet.vertices, tet.tets).sum() == pytest.approx(surface.volume,
                                                                          rel=0.1)
