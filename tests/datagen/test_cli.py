"""A stage run from a workflow sees exactly what `datagen STAGE` parses: the registry's
namespaces and the command lines agree on every flag and default."""

from __future__ import annotations

import pytest

from datagen.cli import STAGES, build_parser

REQUIRED = {"characters": ["--out", "m"], "creatures": ["--out", "m"],
            "supervise": ["--meshes", "m", "--out", "d"], "render": ["--meshes", "m", "--out", "d"]}


@pytest.mark.parametrize("name", sorted(STAGES))
def test_a_stage_namespace_is_what_its_command_line_parses(name: str) -> None:
    parsed = vars(build_parser().parse_args([name, *REQUIRED[name]]))
    parsed.pop("func")
    parsed.pop("command")
    given = dict(zip(REQUIRED[name][::2], REQUIRED[name][1::2], strict=True))
    values = {flag.lstrip("-"): parsed[flag.lstrip("-")] for flag in given}
    assert vars(STAGES[name].namespace(values)) == parsed
