"""A long run in fast mode: 8 devices, one hour of scene time each, server and client RSS sampled.

Fast mode: each device's capture rate is set to ``SPEEDUP`` x the scene's 30 fps, so the scene
clock runs ``SPEEDUP`` times faster than the wall clock; a device takes the newest frame whenever
it is free (skipped frames are counted as dropped, as a busy camera drops them), so an hour of
scene passes in ``WALL_S`` seconds while every device keeps tracking, offloading and rasterising
replies at its real pace. Memory that grows per frame processed or per request served shows up
as a slope; memory that grows with scene time (maps, caches keyed by frame) would too.

Resident memory of the server (``edgeis-server`` child) and of this process (the 8 devices) is
sampled every ``SAMPLE_S``; after the first quarter (warm-up) it must stay within the stated
bounds.
"""

from __future__ import annotations

import asyncio
import os
import statistics
import time

import pytest

from edgeis.client.config import ClientConfig
from edgeis.client.device import DeviceClient
from edgeis.transport import ZenohSettings
from tests.daemon_harness import ServerProcess, rss_kib
from tests.helpers import free_endpoint

DEVICES = 8
SCENE_S = 3600.0
SPEEDUP = 32  # 960 fps: Hello.fps is at most 1000
WALL_S = SCENE_S / SPEEDUP  # 112.5 s
SAMPLE_S = 2.0
SERVER_GROWTH_LIMIT_KIB = 24 * 1024
CLIENT_GROWTH_LIMIT_KIB = 48 * 1024
SOURCE = f"synthetic:easy:frames={int(SCENE_S * 30)}"


def growth_after_warmup(samples: list[tuple[float, int]]) -> int:
    """Median RSS of the last quarter minus that of the second quarter, KiB."""
    quarter = len(samples) // 4
    second = [rss for _, rss in samples[quarter : 2 * quarter]]
    last = [rss for _, rss in samples[-quarter:]]
    return int(statistics.median(last) - statistics.median(second))


@pytest.mark.slow
@pytest.mark.timeout(600)
async def test_eight_devices_for_an_hour_of_scene_time_keep_memory_flat(tmp_path):
    server = ServerProcess(
        free_endpoint(), tmp_path / "server.log", "--allow-source", "synthetic:"
    ).start()
    server.wait_ready()
    try:
        devices = [
            DeviceClient(
                ClientConfig(
                    client_id=f"long-{i}",
                    source=SOURCE,
                    fps=30.0 * SPEEDUP,
                    zenoh=ZenohSettings.for_client(server.endpoint),
                    request_timeout_s=5.0,
                    server_wait_s=30.0,
                )
            )
            for i in range(DEVICES)
        ]
        server_rss: list[tuple[float, int]] = []
        client_rss: list[tuple[float, int]] = []

        async def sample() -> None:
            while True:
                now = time.monotonic()
                server_rss.append((now, server.rss_kib()))
                client_rss.append((now, rss_kib(os.getpid())))
                await asyncio.sleep(SAMPLE_S)

        sampler = asyncio.create_task(sample())
        started = time.monotonic()
        reports = await asyncio.gather(*(device.run(SCENE_S) for device in devices))
        elapsed = time.monotonic() - started
        sampler.cancel()
    finally:
        assert server.stop() == 0, server.text()[-3000:]
    frames = sum(r.frames for r in reports)
    answered = sum(r.offloads_answered for r in reports)
    server_growth = growth_after_warmup(server_rss)
    client_growth = growth_after_warmup(client_rss)
    print(
        f"\n{DEVICES} devices x {SCENE_S / 60:.0f} min of scene in {elapsed:.0f} s: "
        f"{frames} frames processed, {answered} offloads answered, errors "
        f"{sum(sum(r.errors.values()) for r in reports)}; server RSS "
        f"{server_rss[0][1] // 1024} -> {server_rss[-1][1] // 1024} MiB "
        f"(after warm-up {server_growth / 1024:+.1f} MiB); client process RSS "
        f"{client_rss[0][1] // 1024} -> {client_rss[-1][1] // 1024} MiB "
        f"(after warm-up {client_growth / 1024:+.1f} MiB)"
    )
    assert all(r.seconds == WALL_S for r in reports)  # the scene clock ran SPEEDUP x faster
    assert all(r.offloads_answered > 50 for r in reports)
    assert server_growth < SERVER_GROWTH_LIMIT_KIB
    assert client_growth < CLIENT_GROWTH_LIMIT_KIB
