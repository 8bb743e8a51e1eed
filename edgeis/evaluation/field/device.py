"""A simulated device of the field: its ``DevicePipeline``, link and virtual-time bookkeeping
(the rules are in ``edgeis.evaluation.field.engine``'s docstring)."""

from __future__ import annotations

import heapq
import itertools
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from edgeis.client.config import ClientConfig
from edgeis.client.observers import Scoring
from edgeis.client.pipeline import (
    CostMeter,
    DevicePipeline,
    FixedCost,
    FrameStep,
    MeasuredCost,
    device_hello,
)
from edgeis.client.recording import STREAM_SUFFIX, RequestRecorder
from edgeis.client.report import ClientReport, VirtualSampler
from edgeis.datasets import open_source
from edgeis.datasets.recent import RecentFrames
from edgeis.evaluation.field.clock import DELIVER, DEVICE, SimLink
from edgeis.evaluation.field.headroom import AgeSensitivity
from edgeis.evaluation.transfer_bound import BOUNDS, TruthLabelled
from edgeis.netem import NetworkProfile
from edgeis.protocol import (
    METHOD_INFER,
    SERVICE_SEGMENTATION,
    InferReply,
    InferRequest,
    encode_request,
)
from edgeis.server.config import SegmenterConfig

if TYPE_CHECKING:
    from edgeis.evaluation.field.engine import FieldConfig, FieldWorld

HELLO_BYTES = 200  # a Hello and its reply: one small packet each way
WALL_CLOCK_BASE_S = 1.7e9  # virtual t = 0 as a wall-clock time, for capture_time_s
ENVELOPE_REQUEST_ID = 1  # every envelope carries this id: sizes do not drift with a counter
REQUEST_TIMEOUT = "RequestTimeout"


@dataclass(frozen=True, kw_only=True)
class DeviceTiming:
    """Device step costs: measured on this machine (``measured``) or fixed, ms.

    process_ms: track a frame and gather its signals; prepare_ms: partition and encode a sent
    frame; accept_ms: rasterise a reply and update the tracker.
    """

    measured: bool = True
    process_ms: float = 10.0
    prepare_ms: float = 5.0
    accept_ms: float = 3.0

    def meter(self) -> CostMeter:
        """The pipeline's cost meter: the device thread's CPU time (``time.thread_time``, which
        other processes on a shared host do not inflate), or the fixed figures."""
        if self.measured:
            return MeasuredCost(time.thread_time)
        return FixedCost(
            process_ms=self.process_ms, prepare_ms=self.prepare_ms, accept_ms=self.accept_ms
        )


@dataclass(frozen=True, kw_only=True)
class DeviceSpec:
    """One device of the field: its name, scene, link (``network`` names it in the report) and
    the seed of its link's randomness."""

    name: str
    source: str
    network: str
    profile: NetworkProfile
    seed: int | str


@dataclass(eq=False)
class Pending:
    """A request out: what was sent, when it left, its deadline, its bytes, and whether it was
    settled."""

    step: FrameStep
    request: InferRequest | None  # None: the device's own model ran it
    sent_s: float
    deadline_s: float
    bytes_up: int
    settled: bool = False


@dataclass(order=True)
class Inbound:
    """Something the device thread handles when it is free: a reply, an error, a timeout, or
    masks of its own model."""

    at: float
    seq: int
    pending: Pending = field(compare=False)
    reply: InferReply | None = field(compare=False, default=None)
    status: str | None = field(compare=False, default=None)  # a failure's reason
    masks: list[tuple[int, float, np.ndarray]] | None = field(compare=False, default=None)
    bytes_down: int = field(compare=False, default=0)


def mask_ages(step: FrameStep) -> list[int]:
    """Frames since the edge frame of each mask shown on ``step`` (masks of unknown source
    left out)."""
    index = step.frame.index
    return [index - o.source_frame for o in step.signals.objects if o.source_frame is not None]


class FieldDevice:
    """One simulated device: its pipeline, link and the virtual-time bookkeeping."""

    def __init__(self, spec: DeviceSpec, config: FieldConfig, world: FieldWorld) -> None:
        self.spec = spec
        self.world = world
        self.config = config
        system = config.system
        names = SegmenterConfig().oracle_class_names
        on_device = None
        if system.on_device:  # the oracle's accuracy, the mobile profile's time (virtual)
            if config.mobile_ms is None:
                raise ValueError(f"system {system.name!r} runs the model on the device: "
                                 "give the simulation a mobile profile")  # fmt: skip
            on_device = SegmenterConfig(name="oracle", oracle_class_names=names)
        self.source = RecentFrames(open_source(spec.source))  # the bound re-reads each frame
        bound = None
        if system.tracker in BOUNDS:  # the ceiling of a transfer, from the ground truth
            bound = TruthLabelled(BOUNDS[system.tracker](self.source))
        # A bound is no device tracker: the pipeline gets it in place of the configured one.
        device_tracker = {} if bound is not None else {"tracker": system.tracker}
        client = ClientConfig(
            client_id=spec.name, source=spec.source, **device_tracker,
            policy=system.policy, codec=system.codec, send_size=system.send_size,
            encoding=system.encoding(), request_timeout_s=config.request_timeout_s,
            on_device=on_device, pacing=config.pacing,
        )  # fmt: skip
        self.fps = self.source.fps
        self.pipeline = DevicePipeline.from_config(
            client, fps=self.fps, source_ref=self.source.ref,
            intrinsics=self.source.intrinsics, cost=config.timing.meter(), tracker=bound,
        )  # fmt: skip
        self.recorder = self.pipeline.recorder
        self.recorder.resources = VirtualSampler()  # busy share of each virtual second
        self.latest: FrameStep | None = None  # the newest processed frame
        self.scoring = Scoring(self.recorder)
        self.pipeline.observers.append(self.scoring)
        self.sensitivity = AgeSensitivity(self.scoring)
        self.pipeline.observers.append(self.sensitivity)
        self.stream: RequestRecorder | None = None
        if config.record_dir is not None:
            hello = device_hello(spec.name, self.source.intrinsics, fps=self.fps,
                                 tracker=self.pipeline.tracker.name)  # fmt: skip
            self.stream = RequestRecorder(config.record_dir / f"{spec.name}{STREAM_SUFFIX}",
                                          hello=hello)  # fmt: skip
            self.pipeline.observers.append(self.stream)
        self.link = SimLink(spec.profile, spec.seed)
        self.duration = min(config.seconds, len(self.source) / self.fps)
        self.total = int(self.duration * self.fps)
        self._free_s = 0.0
        self._accelerator_free_s = 0.0
        self._next_index = 0
        self._inbox: list[Inbound] = []
        self._seq = itertools.count()
        self._greeted: set[str] = set()

    def start(self) -> None:
        if self.total > 0:
            self.world.clock.at(0.0, DEVICE, self._step)

    def shown_iou(self) -> float:
        """Mean IoU of the masks shown on the latest scored frame against its ground truth (0
        before any frame was scored; 1 when no object is in view): what the ``oracle`` order
        ranks."""
        last = self.scoring.last
        if last is None:
            return 0.0
        return sum(last.ious.values()) / len(last.ious) if last.ious else 1.0

    def own_need(self, age_weight_per_s: float) -> float:
        """What the device itself knows of its error on the latest frame: its new-content
        share plus ``age_weight_per_s`` x the mean age (s) of its masks (1 + that weight before
        any edge result); what the ``new-content`` orders rank."""
        step = self.latest
        if step is None or not step.signals.has_edge_result:
            return 1.0 + age_weight_per_s
        ages = mask_ages(step)
        age_s = (sum(ages) / len(ages) if ages else self.fps) / self.fps
        return step.signals.new_content_share + age_weight_per_s * age_s

    def report(self) -> ClientReport:
        return self.recorder.report(self.duration)

    def receive(self, entry_at: float, pending: Pending, **what: object) -> None:
        """A result or failure of ``pending`` reaches the device at ``entry_at`` (dropped when
        the request was settled already: its timeout came first)."""
        if pending.settled:
            return
        pending.settled = True
        heapq.heappush(self._inbox, Inbound(entry_at, next(self._seq), pending, **what))

    def _step(self) -> None:
        """Handle what has arrived, then (once nothing more is due) process the newest frame."""
        t = self.world.clock.now
        frame_s = self._next_index / self.fps
        now = t
        while self._inbox and self._inbox[0].at <= now:
            self._handle(heapq.heappop(self._inbox))
            now = max(self._free_s, frame_s)
        if now > t:  # the device was busy with replies: more may have arrived by now
            self.world.clock.at(now, DEVICE, self._step)
            return
        self._process(now)

    def _handle(self, entry: Inbound) -> None:
        pipeline = self.pipeline
        start = max(self._free_s, entry.at)
        if entry.reply is None and entry.masks is None:  # a failure: noticed, nothing to do
            pipeline.failed(entry.status or REQUEST_TIMEOUT)
            self._free_s = max(self._free_s, entry.at)
        else:
            if entry.masks is not None:
                accept_ms = pipeline.accept_masks(entry.pending.step, entry.masks)
            else:
                assert entry.reply is not None
                assert entry.pending.request is not None
                accept_ms = pipeline.accept_reply(
                    entry.pending.step, entry.reply, entry.pending.request
                )
            self.recorder.busy(start, accept_ms / 1e3)
            self._free_s = start + accept_ms / 1e3
            self.recorder.server_id = "on-device" if entry.reply is None else entry.reply.server_id
            pipeline.answered(
                rtt_ms=(entry.at - entry.pending.sent_s) * 1e3,
                bytes_up=entry.pending.bytes_up, bytes_down=entry.bytes_down,
            )  # fmt: skip
        pipeline.end_offload()

    def _process(self, now: float) -> None:
        newest = min(int(now * self.fps + 1e-9), self.total - 1)
        self.pipeline.dropped(newest - self._next_index)
        step = self.latest = self.pipeline.process(self.source.frame(newest))
        cost = step.device_ms / 1e3  # tracking and signals: the camera and scoring are free
        self.recorder.busy(now, cost)
        self._free_s = now + cost
        self._next_index = newest + 1
        if step.send:
            self._offload(step)
        if self._next_index < self.total:
            self.world.clock.at(max(self._free_s, self._next_index / self.fps), DEVICE, self._step)

    def _offload(self, step: FrameStep) -> None:
        pipeline = self.pipeline
        if pipeline.on_device is not None:
            pipeline.begin_offload()
            self._run_on_device(step)
            return
        server_id = self.world.directory.choose(self.spec.name)
        if server_id is None:
            self.recorder.no_server += 1
            return
        pipeline.begin_offload()
        edge = self.world.edges[server_id]
        built = pipeline.encode(
            step, capture_time_s=WALL_CLOCK_BASE_S + step.frame.index / self.fps,
            now_s=self._free_s, model_input=edge.input_sides,
        )  # fmt: skip
        self.recorder.busy(self._free_s, built.prepare_ms / 1e3)
        self._free_s += built.prepare_ms / 1e3
        sent_s = at_s = self._free_s
        if server_id not in self._greeted:  # the first request to a server greets it first
            at_s = self.link.send(self.link.down, self.link.send(self.link.up, at_s, HELLO_BYTES),
                                  HELLO_BYTES)  # fmt: skip
            self._greeted.add(server_id)
            pipeline.greeted(rtt_ms=(at_s - sent_s) * 1e3)
        payload = encode_request(
            service=SERVICE_SEGMENTATION, method=METHOD_INFER, request_id=ENVELOPE_REQUEST_ID,
            timeout_ms=self.config.request_timeout_s * 1e3, message=built.request,
        )  # fmt: skip
        arrived_s = self.link.send(self.link.up, at_s, len(payload))
        pending = Pending(
            step, built.request, sent_s, sent_s + self.config.request_timeout_s, len(payload)
        )
        clock = self.world.clock
        clock.at(arrived_s, DELIVER, lambda: edge.arrive(self, pending, built.request))
        clock.at(
            pending.deadline_s, DELIVER,
            lambda: self.receive(pending.deadline_s, pending, status=REQUEST_TIMEOUT),
        )  # fmt: skip

    def _run_on_device(self, step: FrameStep) -> None:
        """Mobile-only: the device's accelerator runs the model on ``step``'s frame (one frame
        at a time) with no network; its masks land when it is done."""
        on_device = self.pipeline.on_device
        assert on_device is not None and self.config.mobile_ms is not None
        sent_s = self._free_s
        start_s = max(sent_s, self._accelerator_free_s)
        self._accelerator_free_s = start_s + self.config.mobile_ms / 1e3
        masks = on_device.segment(step.frame).found
        pending = Pending(step, None, sent_s, float("inf"), 0)
        self.receive(self._accelerator_free_s, pending, masks=masks)
