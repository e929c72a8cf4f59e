"""Shared fixtures: a real supervision dataset made once per test session."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.fixtures.meshes import write_good_meshes
from tests.fixtures.threads import one_thread  # noqa: F401 (a fixture for every test)

REPO = Path(__file__).resolve().parents[1]
# Split seed chosen so that the five fixture shapes cover train, val and test.
FIXTURE_SPLIT_SEED = 1


def run_datagen(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    """Run the real `datagen` command line in a child process."""
    env = {**os.environ, "ANNY_CACHE_DIR": str(REPO / ".cache/anny"),
           "WARP_CACHE_PATH": str(REPO / ".cache/warp")}
    done = subprocess.run([sys.executable, "-m", "workflows.cli", *args], capture_output=True,
                          text=True, env=env, cwd=REPO, check=False)
    if check and done.returncode != 0:
        raise AssertionError(f"datagen {' '.join(args)} exited {done.returncode}:\n"
                             f"{done.stdout}\n{done.stderr}")
    return done


@pytest.fixture(scope="session")
def supervision_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """DATA folder of `datagen supervise` over five small shapes (fast fTetWild preset)."""
    root = tmp_path_factory.mktemp("supervision")
    write_good_meshes(root / "meshes")
    run_datagen("supervise", "--meshes", str(root / "meshes"), "--out", str(root / "data"),
                "--quality", "fast", "--seed", str(FIXTURE_SPLIT_SEED), "--shard-size", "2",
                "--split-fractions", "0.6", "0.2", "0.2", "--quiet")
    return root / "data"


@pytest.fixture(scope="session")
def supervision_dir(supervision_data: Path) -> Path:
    """DATA/supervision: the shard folder that `train --shards` reads."""
    return supervision_data / "supervision"
