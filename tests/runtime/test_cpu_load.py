"""The busy processes of a loaded-computer evaluation (batmobility.cpu_load): they take CPU
while the block lasts and are gone after it."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

from batmobility.cpu_load import CpuLoad


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process, from /proc (Linux)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def test_busy_processes_spin_while_the_block_lasts_and_end_with_it() -> None:
    with CpuLoad(1) as load:
        (pid,) = load.pids
        time.sleep(1.0)  # includes the spawn start-up (the interpreter's import)
        before = _cpu_s(pid)
        time.sleep(0.5)
        used = _cpu_s(pid) - before
    assert used > 0.15  # it competes for a core (> 30 % of 0.5 s on a 2-core machine)
    assert load.pids == [] and not os.path.exists(f"/proc/{pid}")  # joined and reaped


def test_no_processes_and_a_negative_count() -> None:
    with CpuLoad(0) as load:
        assert load.pids == []
    with pytest.raises(ValueError, match=">= 0"):
        CpuLoad(-1)
