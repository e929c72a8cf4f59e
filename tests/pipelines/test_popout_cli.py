"""`popout`'s lazily built parser: every subcommand builds in full without clashing with the
others' placeholders, and `popout --help` imports none of the heavy modules."""

from __future__ import annotations

import subprocess
import sys

import pytest

from pipelines.cli import COMMANDS, build_parser


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_subcommand_parses_its_own_help(command: str, capsys) -> None:
    parser = build_parser(command)
    with pytest.raises(SystemExit) as done:
        parser.parse_args([command, "--help"])
    assert done.value.code == 0
    assert "usage: popout " + command in capsys.readouterr().out


def test_the_top_level_help_imports_no_subcommand_module() -> None:
    code = ("import sys; from pipelines.cli import main\n"
            "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in sys.modules if m in ('torch', 'trimesh', 'open3d')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip().splitlines()[-1] == "[]"
