"""Print issue 21's goals table from the committed benchmark tables.

For each test set, the project's method's Weight L1 (x100) against the best baseline's (the
lowest of the main-table rows that learn nothing) at each handle count, their ratio, and whether
it meets the goal. Run from the repository root: `python results/goals.py`.
"""

from __future__ import annotations

import csv
import math
import sys
from pathlib import Path

RESULTS = Path(__file__).resolve().parent
# The project's method: the cotangent L of the Delaunay tets the carving classifier keeps,
# chosen over the Laplacian network ("learned") on both validation sets
# (results/families/README.md, "Session 12"). Neither learned row counts as a baseline.
METHOD = "learned_carving"
LEARNED = ("learned", METHOD)
# test set -> (its folder under results/, its goal ratios at 16 and 32 handles)
GOALS = {
    "anny test subjects": ("benchmark", {16: 0.75, 32: 0.8}),
    "held-out instances of seen families": ("benchmark/families-seen", {16: 0.8, 32: 0.8}),
    "held-out families": ("benchmark/families-unseen", {16: 0.9, 32: 1.0}),
}


def read_table(path: Path) -> dict[str, dict[str, float]]:
    """method -> column -> value of a `popout evaluate` table.csv."""
    with path.open(newline="") as handle:
        return {row.pop("method"): {k: float(v) for k, v in row.items()}
                for row in csv.DictReader(handle)}


def best_baseline(table: dict[str, dict[str, float]], count: int) -> tuple[str, float]:
    """The baseline with the lowest Weight L1 at `count` handles, and that Weight L1."""
    scores = {m: row[f"weight_l1_{count}"] for m, row in table.items()
              if m not in LEARNED and not math.isnan(row[f"weight_l1_{count}"])}
    if not scores:
        raise ValueError(f"no baseline scored a shape at {count} handles")
    name = min(scores, key=scores.get)
    return name, scores[name]


def goals_rows(results: Path = RESULTS) -> list[dict]:
    """One row per (test set, handle count): the method, the Laplacian network, the best
    baseline, ratio, goal, met."""
    rows = []
    for test_set, (folder, goals) in GOALS.items():
        table = read_table(results / folder / "table.csv")
        for count, goal in goals.items():
            learned = table[METHOD][f"weight_l1_{count}"]
            baseline, score = best_baseline(table, count)
            rows.append({"test_set": test_set, "table": f"results/{folder}/table.csv",
                         "handles": count, "learned": learned,
                         "network": table.get("learned", {}).get(f"weight_l1_{count}", math.nan),
                         "baseline": baseline,
                         "baseline_l1": score, "ratio": learned / score, "goal": goal,
                         "met": learned / score <= goal})
    return rows


def markdown(rows: list[dict]) -> str:
    """The rows as a Markdown table."""
    lines = [f"| test set | handles | {METHOD} | learned (network) | best baseline | ratio | "
             "goal | met |", "|---|---|---|---|---|---|---|---|"]
    lines += [f"| {r['test_set']} (`{r['table']}`) | {r['handles']} | {r['learned']:.3f} | "
              f"{r['network']:.3f} | "
              f"{r['baseline']} {r['baseline_l1']:.3f} | {r['ratio']:.2f}x | "
              f"<= {r['goal']:g}x | {'yes' if r['met'] else '**no**'} |" for r in rows]
    return "\n".join(lines)


if __name__ == "__main__":
    folder = Path(sys.argv[1]) if len(sys.argv) > 1 else RESULTS
    try:
        print(markdown(goals_rows(folder)))
    except FileNotFoundError as exc:
        sys.exit(f"goals.py: no {exc.filename}; give the results folder that holds "
                 f"benchmark/, benchmark/families-seen/ and benchmark/families-unseen/")
