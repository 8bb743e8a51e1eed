"""Soak: eight replaying devices against a real ``edgeis-server`` in real time.

The run lasts ``EDGEIS_SOAK_S`` seconds (default ``DEFAULT_SOAK_S``; ``EDGEIS_SOAK_S=600`` is
the ten-minute soak). Every request must be answered OK, but for at most one in a thousand
that outlasts its 5 s time-out (none refused, none failed), and the server's resident memory must
not keep growing: over the second half of the run it grows by at most ``NOISE_MIB`` plus
``MAX_SLOPE_MIB_PER_MIN`` a minute, and the fitted slope of the samples is printed.
"""

from __future__ import annotations

import asyncio
import os

import numpy as np
import pytest

from edgeis.client.config import ClientConfig
from edgeis.client.pipeline import DevicePipeline, FixedCost, device_hello
from edgeis.client.recording import RequestRecorder, read_stream
from edgeis.datasets import open_source
from edgeis.loadtest.replay import ReplayStage, run_replay_stage, warm_up
from tests.daemon_harness import ServerProcess
from tests.helpers import free_endpoint

DEFAULT_SOAK_S = 120.0
MAX_SLOPE_MIB_PER_MIN = 2.0
NOISE_MIB = 8.0  # allocator steps: a short run's slope says little
MAX_TIMEOUT_SHARE = 1e-3  # ten-minute runs lost 2 of 5566 replies past the 5 s time-out
SOURCE = "synthetic:easy:seed=0:frames=60"
DEVICES = 8
SEND_EVERY = 30  # frames: 1 request a second per device at 30 fps
SAMPLE_S = 5.0

SOAK_S = float(os.environ.get("EDGEIS_SOAK_S", DEFAULT_SOAK_S))

pytestmark = [pytest.mark.slow, pytest.mark.timeout(SOAK_S + 240)]  # set-up and warm-up


def _streams(folder) -> list:
    """Eight recorded streams of one scene (a device core sending every 30th frame)."""
    source = open_source(SOURCE)
    frames = [source.frame(i) for i in range(len(source))]
    paths = []
    for n in range(DEVICES):
        name = f"soak-{n}"
        client = ClientConfig(client_id=name, tracker="hold", codec="jpeg")
        pipeline = DevicePipeline.from_config(
            client, fps=source.fps, source_ref=source.ref, intrinsics=source.intrinsics,
            cost=FixedCost(),
        )  # fmt: skip
        path = folder / f"{name}.edgeis-requests"
        recorder = RequestRecorder(
            path, hello=device_hello(name, source.intrinsics, fps=source.fps, tracker="hold")
        )
        pipeline.observers.append(recorder)
        for frame in frames:
            step = pipeline.process(frame)
            if (frame.index + n) % SEND_EVERY == 0:
                pipeline.begin_offload()
                pipeline.encode(step, capture_time_s=0.0, now_s=frame.index / source.fps)
                pipeline.end_offload()
        recorder.close()
        paths.append(path)
    return [read_stream(p) for p in paths]


def _slope_mib_per_min(samples: list[tuple[float, int]]) -> float:
    """Least-squares slope of (s, KiB) samples, MiB a minute."""
    t = np.array([s for s, _ in samples])
    kib = np.array([k for _, k in samples], float)
    return float(np.polyfit(t, kib, 1)[0]) * 60 / 1024


async def test_eight_replaying_devices_run_without_errors_or_memory_growth(tmp_path):
    seconds = SOAK_S
    streams = _streams(tmp_path)
    endpoint = free_endpoint()
    server = ServerProcess(endpoint, tmp_path / "server.log", "--allow-source", "synthetic:",
                           "--rate-limit", "0", "--torch-threads", "1").start()  # fmt: skip
    try:
        server.wait_ready()
        await warm_up(streams[:1], endpoint)  # the server opens the (one) scene
        samples: list[tuple[float, int]] = []
        loop = asyncio.get_running_loop()
        started = loop.time()

        async def sample() -> None:
            while True:
                samples.append((loop.time() - started, server.rss_kib()))
                await asyncio.sleep(SAMPLE_S)

        sampler = asyncio.create_task(sample())
        outcomes = await run_replay_stage(
            streams=streams, clients=DEVICES, networks=["wifi-5ghz"] * 5 + ["lte"] * 3,
            router=endpoint, rate_scale=1.0, seconds=seconds, request_timeout_s=5.0,
            repeat=True,
        )  # fmt: skip
        sampler.cancel()
    finally:
        server.stop()
    row = ReplayStage(clients=DEVICES, seconds=seconds, outcomes=outcomes).to_dict()
    print(f"soak {seconds:g} s: {row['requests']} requests {row['status_counts']}, latency p50 "
          f"{row['latency_ms_p50']} p99 {row['latency_ms_p99']} ms, RSS "
          f"{samples[0][1] / 1024:.1f} -> {samples[-1][1] / 1024:.1f} MiB")  # fmt: skip
    others = {k: v for k, v in row["status_counts"].items() if k != "OK"}
    assert set(others) <= {"RequestTimeout"}  # nothing refused, nothing failed on the server
    assert sum(others.values()) <= MAX_TIMEOUT_SHARE * row["requests"]
    assert row["requests"] >= 0.8 * DEVICES * seconds * 30 / SEND_EVERY
    second_half = [s for s in samples if s[0] >= seconds / 2]
    growth_mib = (second_half[-1][1] - second_half[0][1]) / 1024
    minutes = (second_half[-1][0] - second_half[0][0]) / 60
    print(f"second half: {growth_mib:+.1f} MiB in {minutes:.1f} min, fitted slope "
          f"{_slope_mib_per_min(second_half):+.2f} MiB/min")  # fmt: skip
    assert growth_mib <= NOISE_MIB + MAX_SLOPE_MIB_PER_MIN * minutes
