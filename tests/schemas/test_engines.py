"""The local engine: in-process and process-pool runs write the same shards; engines are found by
name, and engine choices on the command line are checked."""

from __future__ import annotations

from pathlib import Path

import pytest

from datagen.jobs.runner import run_stage
from schemas.engines import LocalEngine, engine_class, make_engine
from tests.workflows.stages import KIND, text_inputs, text_stage


def test_a_process_pool_writes_what_one_process_writes(tmp_path: Path) -> None:
    items = text_inputs(tmp_path / "inputs", 3)
    ticks: list[int] = []
    outcomes = list(LocalEngine(1).map(lambda task: task * 2, [1, 2, 3], ticks.append))
    assert [(o.index, o.value, o.error) for o in outcomes] == [(0, 2, None), (1, 4, None),
                                                               (2, 6, None)]
    one = run_stage(text_stage(), items, tmp_path / "one", engine=LocalEngine(1),
                    progress=False)
    pool = run_stage(text_stage(), items, tmp_path / "pool", engine=LocalEngine(2),
                     progress=False)
    assert one.computed == pool.computed == 3 and one.ok and pool.ok
    names = sorted(p.name for p in (tmp_path / "one" / KIND).iterdir())
    assert names == sorted(p.name for p in (tmp_path / "pool" / KIND).iterdir())
    for name in names:
        assert (tmp_path / "one" / KIND / name).read_bytes() == (
            tmp_path / "pool" / KIND / name).read_bytes()


@pytest.mark.parametrize(("name", "options", "message"), [
    ("spark", {}, "unknown engine 'spark'"),
    ("local", {"address": "10.0.0.1:6379"}, "--address needs --engine ray"),
    ("local", {"workers": 0}, "--workers must be at least 1"),
])
def test_bad_engine_choices_are_one_line(name: str, options: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        make_engine(name, **options)


def test_the_ray_engine_is_found_by_name() -> None:
    from workflows.ray_engine import RayEngine

    assert engine_class("ray") is RayEngine and engine_class("local") is LocalEngine
