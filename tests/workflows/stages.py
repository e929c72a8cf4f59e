"""Small real stages for engine tests: one row per text input, optionally slow or crashing.

They live in an importable module (not a test file) because Ray workers unpickle a stage's
process function by reference.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

from datagen.jobs.runner import discover_inputs
from datagen.jobs.units import InputItem, Rows, Stage

KIND = "failures"  # a real shard kind with only string columns, so rows are easy to make


def text_rows(item: InputItem, params: dict[str, Any]) -> Rows:
    """One row naming the input, after `seconds`; the first call for `crash_source` (once per
    `crash_marker` file) kills its worker process, as a lost node would."""
    marker = params.get("crash_marker")
    if marker and item.source == params["crash_source"] and not Path(marker).exists():
        Path(marker).write_text(str(os.getpid()))
        os._exit(1)
    time.sleep(params["seconds"])
    row = {"stage": "text", "source": item.source, "source_sha256": item.sha256, "step": "text",
           "error_class": "", "message": item.path.read_text(), "unit": ""}
    return {KIND: [row]}


def text_stage(seconds: float = 0.0, **runtime: Any) -> Stage:
    """One input per unit; `runtime` may hold `crash_source` and `crash_marker`."""
    return Stage("text", (KIND,), {"word": "hello"}, text_rows, shard_size=1,
                 runtime={"seconds": seconds, **runtime})


def text_inputs(root: Path, count: int) -> list[InputItem]:
    """`count` small text files under `root`, discovered as a stage's inputs."""
    root.mkdir(parents=True, exist_ok=True)
    for i in range(count):
        (root / f"input-{i:02d}.txt").write_text(f"text {i}")
    items, failures = discover_inputs(root, (".txt",), "text")
    assert not failures
    return items
