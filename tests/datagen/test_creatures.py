"""`datagen creatures` as a stage: URIs, byte-identical reruns, resumption, failures recorded,
one-line errors, and metadata that `supervise` splits by family."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pyarrow.parquet as pq
import trimesh
from PIL import Image

from datagen.creatures.registry import FAMILIES
from datagen.jobs.sources import find_meshes
from datagen.jobs.splits import item_split
from datagen.jobs.units import InputItem
from schemas.conventions import UNSEEN_FAMILIES
from tests.conftest import run_datagen

SMALL = ("--family", "serpents", "robots", "--per-family", "2", "--poses", "2", "--quiet")


def _files(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file()}


def test_the_same_seed_writes_the_same_bytes_on_one_or_two_workers(tmp_path: Path) -> None:
    run_datagen("creatures", "--out", str(tmp_path / "a"), "--seed", "3", *SMALL)
    run_datagen("creatures", "--out", str(tmp_path / "b"), "--seed", "3", "--workers", "2",
                *SMALL)
    run_datagen("creatures", "--out", str(tmp_path / "c"), "--seed", "4", *SMALL)
    a, b, c = (_files(tmp_path / name) for name in "abc")
    meshes = sorted(name for name in a if name.endswith(".ply"))
    assert meshes == [f"{f}/{f}-{i:04d}/pose-{p:02d}.ply" for f in ("robots", "serpents")
                      for i in range(2) for p in range(2)]
    assert a == b
    assert all(a[name] != c[name] for name in meshes)
    rows = pq.read_table(tmp_path / "a" / "metadata.parquet").to_pylist()
    assert sorted(r["file"] for r in rows) == meshes
    for row in rows:
        mesh = trimesh.load(tmp_path / "a" / row["file"], process=False)
        assert mesh.is_watertight and mesh.body_count == 1 and mesh.volume > 0
        assert row["topology"] == row["subject"] and row["subject"].startswith(row["family"])
        assert set(json.loads(row["params"])) == {
            f for f in FAMILIES[row["family"]].params.__dataclass_fields__}


def test_a_file_uri_writes_to_its_path(tmp_path: Path) -> None:
    # The bug: --out file:///... used to write to ./file:/... and then crash.
    out = tmp_path / "wf" / "out"
    done = run_datagen("creatures", "--out", f"file://{out}", "--family", "serpents",
                       "--per-family", "1", "--poses", "2", "--sheet", str(tmp_path / "s.png"),
                       "--quiet")
    assert (out / "metadata.parquet").is_file()
    assert (out / "serpents" / "serpents-0000" / "pose-01.ply").is_file()
    assert not (Path.cwd() / "file:").exists()
    assert "wrote 2 meshes of 1 instances" in done.stdout
    with Image.open(tmp_path / "s.png") as sheet:  # one row (a family) of four tiles
        assert sheet.width > 3 * sheet.height


def test_a_rerun_skips_finished_instances_and_remakes_missing_ones(tmp_path: Path) -> None:
    out = tmp_path / "out"
    run_datagen("creatures", "--out", str(out), *SMALL)
    before = _files(out)
    kept = out / "robots" / "robots-0000" / "pose-01.ply"
    os.utime(kept, (0, 0))
    lost = out / "serpents" / "serpents-0001"
    for path in lost.iterdir():
        path.unlink()
    run_datagen("creatures", "--out", str(out), *SMALL)
    assert _files(out) == before
    assert kept.stat().st_mtime == 0  # not rewritten


def test_a_run_of_other_families_adds_to_the_metadata(tmp_path: Path) -> None:
    out = tmp_path / "out"
    run_datagen("creatures", "--out", str(out), "--family", "robots", "--per-family", "2",
                "--poses", "1", "--quiet")
    run_datagen("creatures", "--out", str(out), "--family", "serpents", "--per-family", "1",
                "--poses", "2", "--quiet")
    rows = pq.read_table(out / "metadata.parquet").to_pylist()
    assert [r["file"] for r in rows] == ["serpents/serpents-0000/pose-00.ply",
                                         "serpents/serpents-0000/pose-01.ply",
                                         "robots/robots-0000/pose-00.ply",
                                         "robots/robots-0001/pose-00.ply"]


def test_one_broken_instance_is_a_failure_row_and_the_rest_is_written(tmp_path: Path) -> None:
    out = tmp_path / "out"
    run_datagen("creatures", "--out", str(out), *SMALL)
    (out / "robots" / "robots-0001" / "instance.json").write_text("{not json")
    done = run_datagen("creatures", "--out", str(out), *SMALL, check=False)
    assert done.returncode == 1
    assert "FAILED robots/robots-0001 [generate] JSONDecodeError" in done.stderr
    failures = pq.read_table(out / "failures.parquet").to_pylist()
    assert [(f["source"], f["stage"]) for f in failures] == [("robots/robots-0001", "creatures")]
    rows = pq.read_table(out / "metadata.parquet").to_pylist()
    assert {r["subject"] for r in rows} == {"robots-0000", "serpents-0000", "serpents-0001"}


def test_a_rerun_with_another_seed_and_bad_counts_are_one_line_errors(tmp_path: Path) -> None:
    out = tmp_path / "out"
    run_datagen("creatures", "--out", str(out), "--family", "serpents", "--per-family", "1",
                "--poses", "1", "--quiet")
    other = run_datagen("creatures", "--out", str(out), "--family", "serpents",
                        "--per-family", "1", "--poses", "1", "--seed", "9", "--quiet",
                        check=False)
    assert other.returncode == 2
    assert other.stderr.strip() == (f"error: {out}/metadata.parquet was written with seed 0, "
                                    "not 9: use a fresh --out folder")
    zero = run_datagen("creatures", "--out", str(tmp_path / "z"), "--per-family", "0",
                       check=False)
    assert zero.returncode == 2
    assert zero.stderr.strip() == ("error: --per-family and --poses must be at least 1, got 0 "
                                   "and 4")
    assert not (tmp_path / "z").exists()


def _item(family: str, index: int) -> InputItem:
    subject = f"{family}-{index:04d}"
    return InputItem(Path(f"{family}/{subject}/pose-00.ply"), f"{family}/{subject}/pose-00.ply",
                     "0" * 64, {"family": family, "subject": subject, "pose": "pose-00"})


def test_a_family_split_keeps_unseen_families_whole_in_test() -> None:
    splits: dict[str, set[str]] = {}
    for family in FAMILIES:
        for index in range(40):
            group, split = item_split(_item(family, index), "auto", 0, (0.8, 0.1, 0.1))
            assert group == f"{family}/{family}-{index:04d}"
            splits.setdefault(family, set()).add(split)
    assert set(UNSEEN_FAMILIES) < set(FAMILIES)
    for family, seen in splits.items():
        # Unseen families are test as a whole; seen ones keep held-out (test) instances.
        assert seen == ({"test"} if family in UNSEEN_FAMILIES else {"train", "val", "test"})


def test_supervise_reads_the_family_from_the_metadata(tmp_path: Path) -> None:
    out = tmp_path / "out"
    run_datagen("creatures", "--out", str(out), "--family", "serpents", "tentacled",
                "--per-family", "1", "--poses", "2", "--quiet")
    items, failures = find_meshes(out, "supervision")
    assert not failures and len(items) == 4
    for item in items:
        family = item.source.split("/")[0]
        assert item.extra["family"] == family and item.extra["topology"] == item.extra["subject"]
        assert isinstance(item.extra["contact_gap"], float)
        split = item_split(item, "auto", 0, (0.8, 0.1, 0.1))[1]
        assert split == "test" or family not in UNSEEN_FAMILIES
