"""Faults, end to end: the real daemon killed and restarted, a 5 s network outage.

Each test runs a ``DeviceClient`` (synthetic scene, "hold" tracker, zenoh peer mode that
reconnects every 250 ms .. 1 s) against ``edgeis-server`` as a child process and records, from
the device's own recorder, when each frame was shown (with the age of its mask) and when each
offload was answered or failed. The device must keep producing masks through the fault (their
age grows), notice it (failed or unsendable offloads), and be answered again within
``RECOVERY_LIMIT_S`` of the server's (or the link's) return.
"""

from __future__ import annotations

import asyncio
import logging
import time
from dataclasses import dataclass, field

import pytest

import edgeis.client.device as device_module
from edgeis.client.config import ClientConfig
from edgeis.client.device import DeviceClient
from edgeis.client.report import ClientReport
from edgeis.netem import ShapingProxy
from edgeis.transport import AsyncZenoh, ZenohSettings
from tests.daemon_harness import HonestDevice, ServerProcess
from tests.helpers import free_endpoint

RECOVERY_LIMIT_S = 2.0
SOURCE = "synthetic:easy:frames=900"


@dataclass
class Timeline:
    """When (time.monotonic) the device showed frames and got offloads answered or failed."""

    frames: list[tuple[float, float | None]] = field(default_factory=list)  # (t, mask age ms)
    answered: list[float] = field(default_factory=list)
    failed: list[tuple[float, str]] = field(default_factory=list)

    @classmethod
    def watch(cls, device: DeviceClient) -> Timeline:
        """Record ``device``'s recorder calls (its methods wrapped on the instance)."""
        timeline = cls()
        recorder = device.recorder
        frame, answered, failed = recorder.frame, recorder.answered, recorder.failed

        def on_frame(device_ms, age_ms, **when) -> None:  # device thread
            timeline.frames.append((time.monotonic(), age_ms))
            frame(device_ms, age_ms, **when)

        def on_answered(*args) -> None:
            timeline.answered.append(time.monotonic())
            answered(*args)

        def on_failed(reason: str) -> None:
            timeline.failed.append((time.monotonic(), reason))
            failed(reason)

        recorder.frame, recorder.answered, recorder.failed = on_frame, on_answered, on_failed
        return timeline

    def frames_between(self, start: float, end: float) -> int:
        return sum(1 for t, _ in self.frames if start <= t < end)

    def oldest_mask_ms(self, start: float, end: float) -> float:
        return max((age or 0.0) for t, age in self.frames if start <= t < end)

    def first_answer_after(self, moment: float) -> float:
        return min(t for t in self.answered if t > moment)

    async def until_answered(
        self, count: int, run: asyncio.Task[ClientReport], timeout_s: float = 60.0
    ) -> None:
        """Wait for ``count`` answers; a device ``run`` that ended first fails the test with
        its own error."""
        deadline = time.monotonic() + timeout_s
        while len(self.answered) < count:
            if run.done():
                run.result()  # raises the device's error, if it failed
                raise AssertionError(f"the device stopped after {len(self.answered)} answers")
            assert time.monotonic() < deadline, f"only {len(self.answered)} answers"
            await asyncio.sleep(0.05)


def device_config(endpoint: str, client_id: str, **changes) -> ClientConfig:
    return ClientConfig(
        client_id=client_id,
        source=SOURCE,
        zenoh=ZenohSettings.for_client(endpoint),
        request_timeout_s=1.0,
        warmup_timeout_s=5.0,
        server_wait_s=30.0,
        **changes,
    )


@pytest.fixture
def server(tmp_path):
    process = ServerProcess(
        free_endpoint(), tmp_path / "server.log", "--allow-source", "synthetic:"
    )
    process.start().wait_ready()
    yield process
    process.stop()


class ServerSightings(logging.Handler):
    """When (time.monotonic) the device's discovery logged a server as up."""

    def __init__(self) -> None:
        super().__init__(logging.INFO)
        self.up: list[float] = []

    def emit(self, record: logging.LogRecord) -> None:
        if record.getMessage().endswith(" is up"):
            self.up.append(time.monotonic())


@pytest.fixture
def sightings():
    handler = ServerSightings()
    discovery = logging.getLogger("edgeis.client.discovery")
    level = discovery.level
    discovery.addHandler(handler)
    discovery.setLevel(logging.INFO)
    yield handler
    discovery.removeHandler(handler)
    discovery.setLevel(level)


async def warm(endpoint: str) -> float:
    """Ask the (restarted) server for one frame of SOURCE; the time it answered.

    The oracle opens a scene on its first request for it (0.5-1 s): a cold start that a real
    model server pays before it serves (weights load at start), so it is not counted as the
    device's recovery.
    """
    async with await AsyncZenoh.open(ZenohSettings.for_client(endpoint)) as probe:
        honest = HonestDevice(probe, "probe", SOURCE)
        await honest.hello()
        await honest.infer_and_check(0)
    return time.monotonic()


@pytest.mark.slow
async def test_server_killed_and_restarted(server, sightings):
    device = DeviceClient(device_config(server.endpoint, "dev-kill"))
    timeline = Timeline.watch(device)
    run = asyncio.create_task(device.run(16.0))
    await timeline.until_answered(5, run)
    killed_at = time.monotonic()
    await asyncio.to_thread(server.kill)
    await asyncio.sleep(3.0)
    server.start()
    serving_at = await asyncio.to_thread(server.wait_ready)
    back_at = await warm(server.endpoint)
    report: ClientReport = await run
    outage_frames = timeline.frames_between(killed_at, serving_at)
    seen_up_s = min(t for t in sightings.up if t > serving_at) - serving_at
    recovery_s = timeline.first_answer_after(back_at) - back_at
    print(
        f"\nserver down {serving_at - killed_at:.1f} s: {outage_frames} frames shown meanwhile, "
        f"oldest mask {timeline.oldest_mask_ms(killed_at, serving_at):.0f} ms; device saw it up "
        f"{seen_up_s:.2f} s after it served; warm {back_at - serving_at:.2f} s after it served; "
        f"device answered {recovery_s:.2f} s after that; report {report.to_dict()}"
    )
    # Masks kept coming: at least half the device's own frame rate over the run (not the
    # camera's 30 fps, which a loaded 2-core host does not give the device anyway).
    assert outage_frames >= 0.5 * report.fps * (serving_at - killed_at)
    assert timeline.oldest_mask_ms(killed_at, serving_at) > 2000  # ... carried forward, ageing
    assert report.no_server > 0 or any(t > killed_at for t, _ in timeline.failed)  # noticed
    assert seen_up_s <= RECOVERY_LIMIT_S  # reconnected: every 250 ms, then at most 1 s apart
    assert recovery_s <= RECOVERY_LIMIT_S
    assert sum(1 for t in timeline.answered if t > back_at) >= 5


@pytest.mark.slow
async def test_five_second_network_outage(server, monkeypatch):
    made: list[ShapingProxy] = []

    def recording_proxy(**kwargs) -> ShapingProxy:  # the device's proxy, kept to cut the link
        made.append(ShapingProxy(**kwargs))
        return made[-1]

    monkeypatch.setattr(device_module, "ShapingProxy", recording_proxy)
    device = DeviceClient(device_config(server.endpoint, "dev-outage", network="wifi-5ghz"))
    timeline = Timeline.watch(device)
    run = asyncio.create_task(device.run(16.0))
    await timeline.until_answered(5, run)
    (proxy,) = made
    cut_at = time.monotonic()
    await proxy.set_outage(5.0)
    back_at = cut_at + 5.0
    await asyncio.sleep(5.0)
    report: ClientReport = await run
    outage_frames = timeline.frames_between(cut_at, back_at)
    recovery_s = timeline.first_answer_after(back_at) - back_at
    failed = [reason for t, reason in timeline.failed if cut_at <= t <= back_at + 1.0]
    print(
        f"\n5 s outage: {outage_frames} frames shown meanwhile, oldest mask "
        f"{timeline.oldest_mask_ms(cut_at, back_at):.0f} ms, offloads failed {failed}; "
        f"answered again {recovery_s:.2f} s after the link returned; report {report.to_dict()}"
    )
    assert outage_frames >= 0.5 * report.fps * 5.0  # masks kept coming, at the device's pace
    assert timeline.oldest_mask_ms(cut_at, back_at) > 3000
    assert failed  # the device noticed: its requests timed out
    assert not any(t < back_at for t in timeline.answered if t > cut_at + 1.5)
    assert recovery_s <= RECOVERY_LIMIT_S
    assert sum(1 for t in timeline.answered if t > back_at) >= 5
