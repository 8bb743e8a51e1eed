"""The status lines of a device and a server, and the device's end-of-run table."""

from __future__ import annotations

import asyncio
import logging
import math

import numpy as np

from edgeis.client.config import ClientConfig
from edgeis.client.report import ClientRecorder
from edgeis.client.status import DeviceSample, format_status, summary_table
from edgeis.server.status import ServerSample, status_fields
from edgeis.server.status import format_status as server_line
from edgeis.transport import ZenohSettings


def test_device_status_line_before_and_after_a_server():
    config = ClientConfig(network="lte", zenoh=ZenohSettings.for_client("tcp/10.0.0.5:7447"))
    recorder = ClientRecorder(client_id="device-0", tracker="edgeis")
    assert format_status(config, recorder, DeviceSample(0.0, 0), DeviceSample(5.0, 0)) == (
        "device-0: starting, server none (waiting on tcp/10.0.0.5:7447), link lte"
    )
    line = format_status(config, recorder, DeviceSample(0.0, 0), DeviceSample(5.0, 47))
    assert line == (
        "device-0: 9.4 fps, 0 offloads answered, rtt p50 -, mask age p50 -, "
        "server none (waiting on tcp/10.0.0.5:7447), link lte"
    )
    for rtt in (40.0, 48.0, 90.0):
        recorder.answered(rtt, 1000, 100)
    recorder.mask_age_ms.append(120.0)
    recorder.server_id = "edge-0"
    line = format_status(config, recorder, DeviceSample(5.0, 47), DeviceSample(10.0, 97))
    assert line == (
        "device-0: 10.0 fps, 3 offloads answered, rtt p50 48 ms, mask age p50 120 ms, "
        "server edge-0, link lte"
    )


def test_summary_table_is_aligned_and_dashes_what_was_not_measured():
    recorder = ClientRecorder(client_id="device-0", tracker="edgeis")
    recorder.frames = 1
    recorder.device_ms.append(12.0)
    recorder.failed("DEADLINE_EXCEEDED")
    report = recorder.report(2.0)
    lines = summary_table(report).splitlines()
    assert math.isnan(report.rtt_ms_p50)
    starts = {len(line) - len(line.split("  ")[-1].lstrip()) for line in lines}
    assert len(starts) == 1  # one value column
    rows = {line[: min(starts)].strip(): line[min(starts) :] for line in lines}
    assert rows["rtt p50 / p95"] == "-" and rows["server"] == "-"
    assert rows["fps"] == "0.5" and rows["device p50 / p95"] == "12.0 / 12.0 ms"
    assert rows["errors"] == "DEADLINE_EXCEEDED 1"


def test_server_status_numbers_over_one_period():
    before = ServerSample(t_s=10.0, requests=100, batches=40, batched=80.0, refused=1)
    after = ServerSample(t_s=15.0, requests=162, batches=60, batched=116.0, refused=4)
    fields = status_fields(before, after, queue_depth=3, queue_capacity=32, clients=2)
    assert fields["requests_per_s"] == 62 / 5 and fields["batch_size"] == 36 / 20
    assert fields["refused"] == 3
    assert server_line("edge-0", fields) == (
        "edge-0: 12.4 req/s, queue 3/32, batch 1.8, clients 2, refused 3"
    )
    idle = status_fields(after, after, queue_depth=0, queue_capacity=32, clients=0)
    assert idle["batch_size"] == 0.0 and idle["requests_per_s"] == 0.0
    assert server_line("edge-0", idle) == (
        "edge-0: 0.0 req/s, queue 0/32, batch -, clients 0, refused 0"
    )


async def test_a_running_server_logs_its_status(caplog):
    from edgeis.client.edge import EdgeStub
    from edgeis.encoding.still import StillEncoder
    from edgeis.protocol import Hello, InferRequest
    from edgeis.server.config import ServerConfig
    from edgeis.server.service import SegmentationServer
    from edgeis.server.status import log_status
    from edgeis.transport import MemoryNetwork
    from tests.helpers import CornerSquareSegmenter

    network = MemoryNetwork()
    config = ServerConfig(server_id="edge-s")
    caplog.set_level(logging.INFO, logger="edgeis.status")
    async with (
        SegmentationServer(config, CornerSquareSegmenter(), connector=network.open) as server,
        await network.open() as client,
    ):
        ticker = asyncio.create_task(log_status(server, 0.5))
        await asyncio.sleep(0.2)
        stub = EdgeStub(client, timeout_s=5)
        await stub.hello("edge-s", Hello(client_id="d", fx=1, fy=1, cx=0, cy=0, width=32,
                                          height=24, fps=30))  # fmt: skip
        image = StillEncoder(codec="png").encode(np.zeros((24, 32, 3), np.uint8))
        for i in range(3):
            await stub.infer("edge-s", InferRequest(client_id="d", frame_id=i,
                                                    capture_time_s=0.0, image=image))  # fmt: skip
        await asyncio.sleep(0.8)
        ticker.cancel()
    lines = [r.getMessage() for r in caplog.records if r.name == "edgeis.status"]
    assert lines and all(line.startswith("edge-s: ") for line in lines)
    assert any("clients 1" in line and "batch 1.0" in line for line in lines), lines
    assert all("queue 0/32" in line and "refused 0" in line for line in lines)


def test_client_json_dash_prints_the_report_as_json_only_and_quiet_prints_no_status():
    import json
    import subprocess
    import sys

    from tests.helpers import free_endpoint

    result = subprocess.run(
        [sys.executable, "-m", "edgeis.client.app", "--seconds", "1", "--server-wait", "0",
         "--connect", free_endpoint(), "--source", "synthetic:easy", "--json", "-", "--quiet"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)  # nothing but the JSON on stdout
    assert report["client_id"] == "device-0" and report["frames"] > 0
    assert "edgeis.status" not in result.stderr and "fps," not in result.stderr
