"""Devices and edge servers on one virtual clock: the engine of ``edgeis field`` and ``sim``.

Each device is a ``DevicePipeline`` (``edgeis.client.pipeline``) with its own scene and its own
seeded link (netem's ``LinkScheduler`` per direction); each edge server runs the live server's
admission (per-client rate limit, image header guard, queue capacity) and its
``BatchScheduler`` (``edgeis.server.scheduling``: batching, deadlines, order) on the virtual
clock, the ground-truth oracle behind ``BatchInference`` for the masks (real decoding and
contour extraction), or the server's Mask R-CNN on the encoded frames (``EdgeModel``), and an
``EdgeCostModel`` for how long each batch's model call takes.
Devices pick their server with the live discovery rule (``choose_server``) from the loads the
servers publish every ``stats_period_s``.

Virtual-time rules, as on the live device: frames arrive at ``i / fps``; the device thread runs
one step at a time, so a frame whose predecessor is still being processed is skipped (the
camera keeps only its newest frame); a sent frame is encoded on the device thread right after it
was processed; replies are rasterised on the device thread when they arrive, before the next
frame; a request not answered within the client's timeout fails as ``RequestTimeout`` (a late
reply is dropped). A device's first request to a server greets it (one small packet each way).
Device steps cost what the ``CostMeter`` says (the thread's CPU time, or fixed figures).
Each request's and reply's bytes are those of its real envelope. Event order at one instant:
deliveries, then server steps, then device steps, each in the order they were scheduled, so a
run with fixed device costs is deterministic.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2

from edgeis.client.config import ClientConfig
from edgeis.client.discovery import choose_server
from edgeis.evaluation.field.clock import SERVER, VirtualClock
from edgeis.evaluation.field.costs import EdgeCostModel
from edgeis.evaluation.field.device import DeviceSpec, DeviceTiming, FieldDevice
from edgeis.evaluation.field.edge import EdgeModel, EdgeSpec, FieldEdge
from edgeis.evaluation.systems import SystemSpec

__all__ = [
    "DeviceSpec", "DeviceTiming", "Directory", "EdgeModel", "EdgeSpec", "FieldConfig",
    "FieldDevice", "FieldEdge", "FieldWorld",
]  # fmt: skip


@dataclass(frozen=True, kw_only=True)
class FieldConfig:
    """One run: ``system`` on every device, ``servers`` edge servers (ids ``server_ids`` when
    given), ``seconds`` of virtual time. mobile_ms: the device's own model time, ms, for
    on-device systems. record_dir: write each device's request stream here
    (``<name>.edgeis-requests``, ``edgeis.client.recording``). pacing: the devices' pacing by
    the server's queue wait (``ClientConfig.pacing``). model: the edge's Mask R-CNN on the
    encoded frames; None: the ground-truth oracle."""

    system: SystemSpec
    devices: tuple[DeviceSpec, ...]
    edge: EdgeCostModel
    seconds: float
    servers: int = 1
    server: EdgeSpec = field(default_factory=EdgeSpec)
    timing: DeviceTiming = field(default_factory=DeviceTiming)
    request_timeout_s: float = 2.0
    mobile_ms: float | None = None
    server_ids: tuple[str, ...] | None = None
    record_dir: Path | None = None
    pacing: float = ClientConfig.pacing
    model: EdgeModel | None = None

    def ids(self) -> tuple[str, ...]:
        """The servers' ids."""
        if self.server_ids is not None:
            if len(self.server_ids) != self.servers:
                raise ValueError(f"{self.servers} servers but {len(self.server_ids)} ids")
            return self.server_ids
        return tuple(f"edge-{n}" for n in range(self.servers))


class Directory:
    """The servers' loads as their last published Stats say ((queue + in flight) / capacity)."""

    def __init__(self, server_ids: Sequence[str]) -> None:
        self.loads = {sid: 0.0 for sid in server_ids}  # no Stats yet: idle

    def choose(self, salt: str) -> str | None:
        """The server the device ``salt`` picks by the live discovery rule."""
        return choose_server(self.loads, salt)


class FieldWorld:
    """The devices, servers, directory and clock of one run."""

    def __init__(self, config: FieldConfig) -> None:
        if not config.devices:
            raise ValueError("a field needs at least one device")
        cv2.setNumThreads(1)  # thread_time counts one thread: keep OpenCV's work on it
        self.config = config
        self.clock = VirtualClock()
        ids = config.ids()
        self.directory = Directory(ids)
        self.edges = {sid: FieldEdge(sid, config, self) for sid in ids}
        self.devices = [FieldDevice(spec, config, self) for spec in config.devices]

    def run(self) -> None:
        """Simulate to the end of every device's run."""
        for device in self.devices:
            device.start()
        end = max(device.duration for device in self.devices)
        period = self.config.server.stats_period_s
        for n in range(1, int(end / period) + 1):  # the servers' Stats, as devices read them
            self.clock.at(n * period, SERVER, self._publish)
        self.clock.run(end)
        for device in self.devices:
            if device.stream is not None:
                device.stream.close()

    def _publish(self) -> None:
        for sid, edge in self.edges.items():
            self.directory.loads[sid] = edge.load
