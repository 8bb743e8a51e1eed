"""Child processes of a local deployment: failures and overruns named, children stopped, and
device command lines."""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import pytest

import edgeis.processes as processes
from edgeis.processes import device_command


def test_device_processes_that_fail_or_overrun_are_named_and_stopped(tmp_path, monkeypatch):
    monkeypatch.setattr(processes, "DEVICE_GRACE_S", 1.0)
    sleeper = [sys.executable, "-c", "import time; time.sleep(60)"]
    failing = [sys.executable, "-c", "raise SystemExit(3)"]
    started = time.monotonic()
    with pytest.raises(ChildProcessError, match="still running"):
        processes.run_device_processes([sleeper], [tmp_path / "a.json"], run_s=0.0)
    assert time.monotonic() - started < 20  # stopped, not waited for
    with pytest.raises(ChildProcessError, match=r"device 0 \(exit 3\)"):
        processes.run_device_processes([failing], [tmp_path / "b.json"], run_s=5.0)
    before = _children()
    with pytest.raises(FileNotFoundError):  # the second cannot start: the first is stopped
        processes.run_device_processes(
            [sleeper, ["/no/such/program"]], [tmp_path / "c.json"] * 2, run_s=5.0
        )
    assert _children() == before


def _children() -> set[int]:
    """Pids of this process's live children (Linux /proc)."""
    tasks = Path(f"/proc/{os.getpid()}/task")
    if not tasks.is_dir():
        pytest.skip("needs Linux /proc to list child processes")
    return {int(pid) for task in tasks.iterdir() for pid in (task / "children").read_text().split()}


def test_a_device_command_seeds_its_link_as_asked(tmp_path):
    def seed_of(command: list[str]) -> str:
        return command[command.index("--network-seed") + 1]

    common = dict(source="synthetic:easy", seconds=1.0, network="lte", json_path=tmp_path / "r")
    assert seed_of(device_command(2, "tcp/127.0.0.1:1", **common)) == "2"
    assert seed_of(device_command(0, "tcp/127.0.0.1:1", network_seed=5, **common)) == "5"
