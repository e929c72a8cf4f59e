"""results/goals.py: the goals table is read from the benchmark tables, against the best
baseline at each handle count."""

from __future__ import annotations

import csv
import importlib.util
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
_SPEC = importlib.util.spec_from_file_location("goals", REPO / "results" / "goals.py")
goals = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(goals)


def _write_table(path: Path, rows: dict[str, tuple[float, float]]) -> None:
    path.mkdir(parents=True, exist_ok=True)
    with (path / "table.csv").open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["method", "weight_l1_16", "shapes_16", "weight_l1_32", "shapes_32"])
        for method, (h16, h32) in rows.items():
            writer.writerow([method, h16, 24, h32, 24])


def test_each_handle_count_takes_its_own_best_baseline(tmp_path: Path) -> None:
    # the network's row ("learned") is never the best baseline, even where it is lowest
    tables = {"benchmark": {"learned_carving": (0.6, 0.4), "learned": (0.1, 0.1),
                            "poisson": (0.8, 0.6), "nmlap": (1.0, 0.45)},
              "benchmark/families-seen": {"learned_carving": (0.9, 0.5),
                                          "poisson": (1.0, float("nan")),
                                          "knn_graph": (2.0, 1.0)},
              "benchmark/families-unseen": {"learned_carving": (1.0, 0.5), "nmlap": (1.0, 0.4)}}
    for folder, rows in tables.items():
        _write_table(tmp_path / folder, rows)
    rows = {(r["test_set"], r["handles"]): r for r in goals.goals_rows(tmp_path)}
    anny16, anny32 = rows["anny test subjects", 16], rows["anny test subjects", 32]
    assert (anny16["baseline"], anny16["met"]) == ("poisson", True)
    assert anny16["ratio"] == pytest.approx(0.75) and anny16["network"] == 0.1
    assert anny32["baseline"] == "nmlap" and not anny32["met"]
    # a baseline that scored no shape (NaN) is not the best one
    assert rows["held-out instances of seen families", 32]["baseline"] == "knn_graph"
    unseen16 = rows["held-out families", 16]
    assert unseen16["ratio"] == 1.0 and not unseen16["met"]
    assert "**no**" in goals.markdown(list(rows.values()))


def test_the_committed_tables_give_every_row() -> None:
    rows = goals.goals_rows()
    assert len(rows) == 6
    assert all(r["baseline"] not in goals.LEARNED and r["ratio"] > 0 for r in rows)
