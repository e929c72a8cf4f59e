"""End to end: `datagen render` over good and bad meshes into versioned Parquet shards, read
back and checked; determinism; both renderers sharing every draw; `datagen preview`."""

from __future__ import annotations

import argparse
import io
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import trimesh
from PIL import Image
from scipy.ndimage import map_coordinates

import schemas
from datagen.geometry.cameras import Camera, project
from datagen.jobs.manifest import committed_shards, read_manifest
from datagen.render.cli import add_render_parsers, job_from_args
from datagen.render.stage import RenderJob
from tests.fixtures.meshes import capsule_union, split_sphere, write_bad_meshes

FAST = ("--views", "2", "--size", "48", "--query-points", "1500", "--surface-points", "400",
        "--spp", "4", "--quiet")
CAMERA_COLUMNS = ("view", "projection", "K", "world_to_camera", "azimuth_deg", "elevation_deg",
                  "distance", "fill", "fov_deg", "ortho_half_height", "target", "render_seed")
LIGHT_COLUMNS = ("light_kind", "light_colour", "light_irradiance", "light_intensity",
                 "light_direction", "light_position", "light_size", "environment",
                 "environment_sh")


def parse(*args: str) -> argparse.Namespace:
    """A `datagen render` / `datagen preview` command line, parsed."""
    parser = argparse.ArgumentParser(prog="datagen")
    add_render_parsers(parser.add_subparsers(dest="command", required=True))
    return parser.parse_args([str(a) for a in args])


def datagen(*args: str) -> int:
    """Run a `datagen render` / `datagen preview` command line in this process."""
    parsed = parse(*args)
    return parsed.func(parsed)


def rows(data: Path, kind: str) -> list[dict]:
    tables = [schemas.read_shard(path, kind) for path in committed_shards(data, kind)]
    return pa.concat_tables(tables).to_pylist()


def decode(png: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(png)))


def stored_camera(row: dict) -> Camera:
    return Camera(row["projection"], row["width"], row["height"],
                  np.asarray(row["K"]).reshape(3, 3),
                  np.asarray(row["world_to_camera"]).reshape(4, 4), row["near"], row["far"],
                  row["azimuth_deg"], row["elevation_deg"], row["distance"], row["fill"],
                  np.asarray(row["target"]))


@pytest.fixture(scope="module")
def good_meshes(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("good")
    trimesh.creation.icosphere(subdivisions=2).export(folder / "sphere.ply")
    capsule_union().export(folder / "capsules.obj")
    split_sphere().export(folder / "textured.glb")
    return folder


@pytest.fixture(scope="module")
def pyrender_data(good_meshes: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("pyrender") / "data"
    assert datagen("render", "--meshes", good_meshes, "--out", out, "--seed", "5", *FAST) == 0
    return out


def test_render_flags_fill_the_job_fields_they_name() -> None:
    required = ("render", "--meshes", "M", "--out", "O")
    assert job_from_args(parse(*required)) == RenderJob()
    job = job_from_args(parse(*required, "--elevation", "-10", "20", "--light-elevation", "5",
                              "60", "--up", "y", "--lights", "0", "2", "--light-kinds", "point",
                              "--sigmas", "0.02", "--albedo-parts", "2", "3", "--spp", "8",
                              "--require-watertight", "--split-fractions", "0.5", "0.25",
                              "0.25"))
    assert job.cameras.elevation_deg == (-10.0, 20.0) and job.lights.elevation_deg == (5.0, 60.0)
    assert job.cameras.up == job.lights.up == "y"
    assert job.lights.count == (0, 2) and job.lights.kinds == ("point",)
    assert job.samples.sigmas == (0.02,) and job.albedo.parts == (2, 3)
    assert job.settings.spp == 8 and job.require_watertight
    assert job.split_fractions == (0.5, 0.25, 0.25)


def test_bad_inputs_become_failure_rows_and_the_rest_render(tmp_path: Path,
                                                             capsys: pytest.CaptureFixture
                                                             ) -> None:
    meshes = tmp_path / "meshes"
    meshes.mkdir()
    trimesh.creation.icosphere(subdivisions=2).export(meshes / "good_sphere.ply")
    write_bad_meshes(meshes)

    data = tmp_path / "data"
    assert datagen("render", "--meshes", meshes, "--out", data, *FAST) == 1
    failures = {r["source"]: r for r in pq.read_table(data / "failures.parquet").to_pylist()}
    assert set(failures) == {"empty.obj", "noise.obj", "nan.obj", "degenerate.obj", "flat.ply",
                             "dangling.obj"}
    assert all(f["stage"] == "render" and "\n" not in f["message"] for f in failures.values())
    assert failures["dangling.obj"]["step"] == "read"
    assert failures["flat.ply"]["step"] == "samples"
    assert "non-finite" in failures["nan.obj"]["message"]
    printed = capsys.readouterr()
    assert "FAILED empty.obj" in printed.out + printed.err
    # Open, non-manifold and multi-piece surfaces render, and their winding-number labels are
    # kept with the watertight flag telling them apart.
    landed = {r["source"]: r for r in rows(data, "recon_samples")}
    assert set(landed) == {"good_sphere.ply", "open_bowl.ply", "nonmanifold_edge.ply",
                           "three_pieces.stl"}
    assert landed["good_sphere.ply"]["watertight"] and landed["three_pieces.stl"]["watertight"]
    assert not landed["open_bowl.ply"]["watertight"]
    views = rows(data, "render")
    assert sorted(r["source"] for r in views) == sorted(2 * list(landed))

    strict = tmp_path / "strict"
    assert datagen("render", "--meshes", meshes, "--out", strict, "--require-watertight",
                   *FAST) == 1
    strict_failures = pq.read_table(strict / "failures.parquet").to_pylist()
    steps = {r["source"]: r["step"] for r in strict_failures}
    assert steps["open_bowl.ply"] == "check" and steps["nonmanifold_edge.ply"] == "check"


def test_stored_views_decode_and_agree_with_their_cameras(pyrender_data: Path,
                                                          good_meshes: Path) -> None:
    views = rows(pyrender_data, "render")
    assert len(views) == 6
    for row in views:
        rgb, mask, normals = (decode(row[key]) for key in ("image_png", "mask_png",
                                                           "normals_png"))
        assert rgb.shape == (48, 48, 3) and mask.shape == (48, 48) and normals.shape == rgb.shape
        depth = np.asarray(row["depth"], dtype=np.float32).reshape(48, 48)
        assert ((depth > 0) == (mask > 0)).all()
        camera = stored_camera(row)
        mesh = trimesh.load(good_meshes / row["source"], force="mesh")
        uv, z = project(np.asarray(mesh.vertices), camera)
        inside = map_coordinates(mask.astype(float), [uv[:, 1], uv[:, 0]], order=1) > 0
        assert inside.mean() >= 0.99
        assert (depth[mask > 0].min() >= z.min() - 1e-3) and depth.max() <= z.max() + 1e-3
        decoded = normals[mask == 255].astype(np.float32) / 127.5 - 1.0  # render.json's code
        np.testing.assert_allclose(np.linalg.norm(decoded, axis=1), 1.0, atol=0.02)
        assert row["renderer"] == "pyrender" and row["renderer_detail"].startswith("pyrender")
    materials = {r["source"]: r["material"] for r in views}
    assert materials == {"sphere.ply": "random", "capsules.obj": "random",
                         "textured.glb": "texture"}
    textured = next(r for r in rows(pyrender_data, "recon_samples")
                    if r["source"] == "textured.glb")
    rgb = np.asarray(textured["surface_rgb"])
    z = np.asarray(textured["surface_points"])[:, 2]
    assert rgb[z > 0.1, 0].mean() > 0.95 and rgb[z < -0.1, 2].mean() > 0.95


def test_same_seed_same_bytes_and_both_renderers_share_every_draw(
        pyrender_data: Path, good_meshes: Path, tmp_path: Path) -> None:
    again = tmp_path / "again"
    assert datagen("render", "--meshes", good_meshes, "--out", again, "--seed", "5", *FAST) == 0
    for kind in ("render", "recon_samples"):
        ours, theirs = committed_shards(again, kind), committed_shards(pyrender_data, kind)
        assert [p.read_bytes() for p in ours] == [p.read_bytes() for p in theirs]

    traced = tmp_path / "traced"
    assert datagen("render", "--meshes", good_meshes, "--out", traced, "--seed", "5",
                   "--renderer", "mitsuba", *FAST) == 0
    raster_views = sorted(rows(pyrender_data, "render"), key=lambda r: (r["source"], r["view"]))
    traced_views = sorted(rows(traced, "render"), key=lambda r: (r["source"], r["view"]))
    for raster, path_traced in zip(raster_views, traced_views, strict=True):
        for column in CAMERA_COLUMNS + LIGHT_COLUMNS:
            assert raster[column] == path_traced[column], column
        assert path_traced["renderer"] == "mitsuba"
        assert raster["image_png"] != path_traced["image_png"]
    traced_again = tmp_path / "traced_again"
    assert datagen("render", "--meshes", good_meshes, "--out", traced_again, "--seed", "5",
                   "--renderer", "mitsuba", *FAST) == 0
    assert ([p.read_bytes() for p in committed_shards(traced_again, "render")]
            == [p.read_bytes() for p in committed_shards(traced, "render")])
    sample_columns = ("query_points", "occupancy", "surface_points", "surface_rgb")
    for raster, path_traced in zip(rows(pyrender_data, "recon_samples"),
                                   rows(traced, "recon_samples"), strict=True):
        assert all(raster[c] == path_traced[c] for c in sample_columns)

    other = tmp_path / "other"
    assert datagen("render", "--meshes", good_meshes, "--out", other, "--seed", "6", *FAST) == 0
    changed = sorted(rows(other, "render"), key=lambda r: (r["source"], r["view"]))
    assert all(a["world_to_camera"] != b["world_to_camera"]
               for a, b in zip(raster_views, changed, strict=True))


def test_rerun_skips_committed_units(pyrender_data: Path, good_meshes: Path,
                                     capsys: pytest.CaptureFixture) -> None:
    capsys.readouterr()
    units = len(read_manifest(pyrender_data)["units"])
    assert datagen("render", "--meshes", good_meshes, "--out", pyrender_data, "--seed", "5",
                   *FAST) == 0
    assert f"0 computed, {units} already committed" in capsys.readouterr().out


def test_shards_open_without_project_code(pyrender_data: Path) -> None:
    import duckdb
    import pandas as pd

    pattern = str(pyrender_data / "render" / "part-*.parquet")
    [(count, pixels)] = duckdb.sql(
        f"select count(*), sum(len(depth)) from read_parquet('{pattern}')").fetchall()
    assert count == 6 and pixels == 6 * 48 * 48
    frame = pd.read_parquet(committed_shards(pyrender_data, "recon_samples")[0])
    assert (frame["n_query"] == frame["query_points"].map(len)).all()
    meta = schemas.schema_metadata(pq.read_schema(committed_shards(pyrender_data, "render")[0]))
    assert "camera_axes" in meta and "OpenCV" in meta["camera_axes"]


def test_preview_draws_every_panel(pyrender_data: Path, tmp_path: Path) -> None:
    sheet = tmp_path / "sheet.png"
    assert datagen("preview", pyrender_data, "--out", sheet, "--meshes", "2", "--views", "2",
                   "--tile", "64") == 0
    picture = np.asarray(Image.open(sheet))
    assert picture.shape == (4 * (64 + 14), 4 * 64, 3)
    first_mask = picture[14 : 14 + 64, 64:128]
    assert first_mask.max() == 255 and first_mask.min() == 0


def test_characters_get_one_colour_per_body_region(tmp_path: Path) -> None:
    from datagen.characters.writer import write_characters

    write_characters(tmp_path / "people", 1, 1, seed=0, progress=False)
    data = tmp_path / "data"
    assert datagen("render", "--meshes", tmp_path / "people", "--out", data, "--views", "1",
                   "--size", "64", "--query-points", "500", "--surface-points", "4000",
                   "--quiet") == 0
    [row] = rows(data, "recon_samples")
    assert row["subject"] and row["topology"] == "anny-noeyes-notongue"
    assert row["material"] == "random"
    _, counts = np.unique(np.round(np.asarray(row["surface_rgb"]), 4), axis=0,
                          return_counts=True)
    share = np.sort(counts)[::-1] / counts.sum()
    # Arms, legs, torso and the rest (head, hands, feet): four flat colours, blended only on
    # the faces along region borders.
    assert (share >= 0.03).sum() == 4 and share[:4].sum() > 0.9
    [view] = rows(data, "render")
    assert view["split"] in {"train", "val", "test"} and view["group"] == row["subject"]
