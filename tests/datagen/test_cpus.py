"""usable_cpus follows the process's CPU affinity, not the machine's core count."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from datagen.geometry.cpus import usable_cpus

REPORT = (
    "import os\n"
    "from datagen.geometry.cpus import usable_cpus\n"
    "print(usable_cpus(), os.cpu_count())\n"
)


def child_counts(cpus: set[int]) -> tuple[int, int]:
    """(usable_cpus, os.cpu_count) in a child Python started under the affinity mask `cpus`,
    as `taskset` or a container's cpuset would start it."""
    done = subprocess.run(
        [sys.executable, "-c", REPORT], capture_output=True, text=True, check=True,
        preexec_fn=lambda: os.sched_setaffinity(0, cpus),
    )
    usable, machine = done.stdout.split()
    return int(usable), int(machine)


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="no CPU affinity on this OS")
def test_a_process_started_on_fewer_cpus_reports_its_mask() -> None:
    allowed = sorted(os.sched_getaffinity(0))
    for size in {1, len(allowed)}:
        usable, machine = child_counts(set(allowed[:size]))
        assert usable == size
        assert machine >= len(allowed)


def test_without_affinity_it_reports_the_core_count(monkeypatch: pytest.MonkeyPatch) -> None:
    # An OS without affinity masks (macOS, Windows), here on any OS: the call is removed.
    monkeypatch.delattr(os, "sched_getaffinity", raising=False)
    monkeypatch.setattr(os, "cpu_count", lambda: 7)
    assert usable_cpus() == 7
    monkeypatch.setattr(os, "cpu_count", lambda: None)  # "cannot be determined"
    assert usable_cpus() == 1
