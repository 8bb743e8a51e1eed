"""End to end: the real daemon and client processes over zenoh on loopback."""

from __future__ import annotations

import asyncio
import json
import signal
import subprocess
import sys

from edgeis.client.discovery import ServerDirectory
from edgeis.client.trace import MISSED, summarise
from edgeis.transport import AsyncZenoh, ZenohSettings
from tests.helpers import free_endpoint


def test_demo_runs_two_devices_against_the_daemon(tmp_path):
    out = tmp_path / "demo.json"
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "edgeis.cli",
            "demo",
            "--clients",
            "2",
            "--seconds",
            "10",
            "--preset",
            "easy",
            "--json",
            str(out),
            "--trace-dir",
            str(tmp_path / "traces"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert "device-0" in result.stdout and "device-1" in result.stdout
    rows = json.loads(out.read_text())["clients"]
    assert [r["client_id"] for r in rows] == ["device-0", "device-1"]
    for row in rows:
        assert row["frames"] + row["dropped"] == 300
        assert row["frames"] >= 10  # pacing is checked above; this guards against stalls
        # the first request waits for the server's warm-up (the oracle opening the scene)
        assert row["offloads_answered"] >= 1 and row["server_id"] == "demo-edge", row
        assert 0.0 < row["mean_iou"] <= row["mean_iou_after_first_mask"] <= 1.0
        assert 0.0 < row["first_mask_s"] < 10.0
        assert row["bytes_up"] > 10_000 and row["bytes_down"] > 100
        trace = summarise(tmp_path / "traces" / f"{row['client_id']}.jsonl")
        assert trace.frames == row["frames"]  # the run's end may cancel the last one's count:
        assert trace.results in (row["offloads_answered"], row["offloads_answered"] + 1)
        carried = sum(count for method, (count, _) in trace.by_method.items() if method != MISSED)
        assert carried > 0


async def test_daemon_announces_itself_and_stops_cleanly_on_sigterm():
    endpoint = free_endpoint()
    server = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "edgeis.server.daemon",
            "--server-id",
            "edge-sig",
            "--listen",
            endpoint,
            "--log-level",
            "warning",
            "--no-calibrate-batch",  # announcing and stopping, not the start-up measurement
        ],
    )
    try:
        async with await AsyncZenoh.open(ZenohSettings.for_client(endpoint)) as zenoh:
            directory = ServerDirectory(zenoh)
            assert await directory.wait_for_server(30) == "edge-sig"
            server.send_signal(signal.SIGTERM)
            assert await asyncio.to_thread(server.wait, 15) == 0
            for _ in range(100):
                if not directory.alive:
                    break
                await asyncio.sleep(0.05)
            assert directory.alive == frozenset()  # the liveliness token went with it
    finally:
        if server.poll() is None:
            server.kill()
            server.wait()


def test_daemon_rejects_bad_configuration_with_a_message(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "edgeis.server.daemon", "--max-batch", "0"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2
    assert "max_batch" in result.stderr and "Traceback" not in result.stderr
    missing = subprocess.run(
        [
            sys.executable,
            "-m",
            "edgeis.server.daemon",
            "--segmenter",
            "maskrcnn",
            "--weights",
            str(tmp_path / "none.pt"),
            "--listen",
            free_endpoint(),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert missing.returncode == 2
    assert "none.pt" in missing.stderr and "Traceback" not in missing.stderr
