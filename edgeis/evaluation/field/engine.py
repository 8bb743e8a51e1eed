"""Devices and edge servers on one virtual clock: the engine of ``edgeis field`` and ``sim``.

Each device is a ``DevicePipeline`` (``edgeis.client.pipeline``) with its own scene and its own
seeded link (netem's ``LinkScheduler`` per direction); each edge server runs the live server's
admission (per-client rate limit, image header guard, queue capacity) and its
``BatchScheduler`` (``edgeis.server.scheduling``: batching, deadlines, order) on the virtual
clock, the ground-truth oracle behind ``BatchInference`` for the masks (real decoding and
contour extraction), and an ``EdgeCostModel`` for how long each batch's model call takes.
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

import heapq
import itertools
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from edgeis.client.config import ClientConfig
from edgeis.client.discovery import choose_server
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
from edgeis.datasets import GroundTruth, open_source
from edgeis.evaluation.field.costs import EdgeCostModel
from edgeis.evaluation.systems import SystemSpec
from edgeis.evaluation.transfer_bound import BOUNDS, TruthLabelled
from edgeis.netem import LinkScheduler, NetworkProfile
from edgeis.protocol import (
    METHOD_INFER,
    SERVICE_SEGMENTATION,
    InferReply,
    InferRequest,
    ServerTimings,
    StatusCode,
    encode_reply,
    encode_request,
)
from edgeis.server.config import SegmenterConfig, ServerConfig
from edgeis.server.imageguard import ImageHeaderError, check_image_header
from edgeis.server.inference import BatchInference, InferenceResult, RequestFailed
from edgeis.server.ratelimit import RateLimiter
from edgeis.server.scheduling import BatchScheduler, QueueFull, Ticket
from edgeis.server.segmenters import Detection, SegmentationTask, SegmenterError

HELLO_BYTES = 200  # a Hello and its reply: one small packet each way
WALL_CLOCK_BASE_S = 1.7e9  # virtual t = 0 as a wall-clock time, for capture_time_s
ENVELOPE_REQUEST_ID = 1  # every envelope carries this id: sizes do not drift with a counter
REQUEST_TIMEOUT = "RequestTimeout"

_DELIVER, _SERVER, _DEVICE = 0, 1, 2  # event order at one instant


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


class VirtualClock:
    """The event queue: callbacks at virtual times (s), run in (time, kind, schedule) order."""

    def __init__(self) -> None:
        self.now = 0.0
        self._events: list[tuple[float, int, int, Callable[[], None]]] = []
        self._seq = itertools.count()

    def at(self, t: float, kind: int, callback: Callable[[], None]) -> None:
        heapq.heappush(self._events, (t, kind, next(self._seq), callback))

    def run(self, until: float) -> None:
        """Run every event due at or before ``until`` (s)."""
        while self._events and self._events[0][0] <= until:
            t, _, _, callback = heapq.heappop(self._events)
            self.now = t
            callback()


class SimLink:
    """One device's two link directions on virtual time (seeded)."""

    def __init__(self, profile: NetworkProfile, seed: int | str) -> None:
        self.up = LinkScheduler(profile.uplink, seed=f"{seed}-up")
        self.down = LinkScheduler(profile.downlink, seed=f"{seed}-down")
        self._last = {id(self.up): 0.0, id(self.down): 0.0}

    def send(self, direction: LinkScheduler, at_s: float, size_bytes: int) -> float:
        """When ``size_bytes`` offered at ``at_s`` have all arrived, s (MTU-sized packets)."""
        at_s = max(at_s, self._last[id(direction)])  # a link takes packets in order
        self._last[id(direction)] = at_s
        mtu = direction.profile.mtu_bytes
        done = at_s
        for start in range(0, max(size_bytes, 1), mtu):
            delivered = direction.submit(at_s, min(mtu, size_bytes - start) or 1)
            done = max(done, delivered if delivered is not None else done)
        return done


@dataclass(frozen=True, kw_only=True)
class DeviceSpec:
    """One device of the field: its name, scene, link (``network`` names it in the report) and
    the seed of its link's randomness."""

    name: str
    source: str
    network: str
    profile: NetworkProfile
    seed: int | str


@dataclass(frozen=True, kw_only=True)
class EdgeSpec:
    """The edge servers' settings, by ``ServerConfig``'s names and with its defaults: batching,
    queue, order, the per-client rate limit (None = off), how often servers publish their
    load, s."""

    max_batch: int = ServerConfig.max_batch
    max_wait_ms: float = ServerConfig.max_wait_ms
    queue_capacity: int = ServerConfig.queue_capacity
    order: str = "arrival"
    rate_limit_per_s: float | None = ServerConfig.rate_limit_per_s
    rate_limit_burst: float = ServerConfig.rate_limit_burst
    stats_period_s: float = ServerConfig.stats_period_s


@dataclass(frozen=True, kw_only=True)
class FieldConfig:
    """One run: ``system`` on every device, ``servers`` edge servers (ids ``server_ids`` when
    given), ``seconds`` of virtual time. mobile_ms: the device's own model time, ms, for
    on-device systems. record_dir: write each device's request stream here
    (``<name>.edgeis-requests``, ``edgeis.client.recording``). pacing: the devices' pacing by
    the server's queue wait (``ClientConfig.pacing``)."""

    system: SystemSpec
    devices: tuple[DeviceSpec, ...]
    edge: EdgeCostModel
    seconds: float
    servers: int = 1
    server: EdgeSpec = EdgeSpec()
    timing: DeviceTiming = DeviceTiming()
    request_timeout_s: float = 2.0
    mobile_ms: float | None = None
    server_ids: tuple[str, ...] | None = None
    record_dir: Path | None = None
    pacing: float = 0.0

    def ids(self) -> tuple[str, ...]:
        if self.server_ids is not None:
            if len(self.server_ids) != self.servers:
                raise ValueError(f"{self.servers} servers but {len(self.server_ids)} ids")
            return self.server_ids
        return tuple(f"edge-{n}" for n in range(self.servers))


@dataclass(eq=False)
class _Pending:
    """A request out: when it left, its deadline, its bytes, and whether it was settled."""

    step: FrameStep
    sent_s: float
    deadline_s: float
    bytes_up: int
    settled: bool = False


@dataclass(order=True)
class _Inbound:
    """Something the device thread handles when it is free: a reply, an error, a timeout, or
    masks of its own model."""

    at: float
    seq: int
    pending: _Pending = field(compare=False)
    reply: InferReply | None = field(compare=False, default=None)
    status: str | None = field(compare=False, default=None)  # a failure's reason
    masks: list[tuple[int, float, np.ndarray]] | None = field(compare=False, default=None)
    bytes_down: int = field(compare=False, default=0)


class Directory:
    """The servers' loads as their last published Stats say ((queue + in flight) / capacity)."""

    def __init__(self, server_ids: Sequence[str]) -> None:
        self.loads = {sid: 0.0 for sid in server_ids}  # no Stats yet: idle

    def choose(self, salt: str) -> str | None:
        return choose_server(self.loads, salt)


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
        self.source = open_source(spec.source)
        bound = None
        if system.tracker in BOUNDS:  # the ceiling of a transfer, from the ground truth
            bound = TruthLabelled(BOUNDS[system.tracker](self.source))
        client = ClientConfig(
            client_id=spec.name, source=spec.source, tracker=system.tracker,
            policy=system.policy, codec=system.codec, request_timeout_s=config.request_timeout_s,
            on_device=on_device, pacing=config.pacing,
        )  # fmt: skip
        self.fps = self.source.fps
        self.pipeline = DevicePipeline.from_config(
            client, fps=self.fps, source_ref=self.source.ref,
            intrinsics=self.source.intrinsics, cost=config.timing.meter(), tracker=bound,
        )  # fmt: skip
        self.recorder = self.pipeline.recorder
        self.recorder.resources = VirtualSampler()  # busy share of each virtual second
        self.pipeline.observers.append(Scoring(self.recorder))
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
        self._inbox: list[_Inbound] = []
        self._seq = itertools.count()
        self._greeted: set[str] = set()

    def start(self) -> None:
        if self.total > 0:
            self.world.clock.at(0.0, _DEVICE, self._step)

    def report(self) -> ClientReport:
        return self.recorder.report(self.duration)

    def receive(self, entry_at: float, pending: _Pending, **what: object) -> None:
        """A result or failure of ``pending`` reaches the device at ``entry_at`` (dropped when
        the request was settled already: its timeout came first)."""
        if pending.settled:
            return
        pending.settled = True
        heapq.heappush(self._inbox, _Inbound(entry_at, next(self._seq), pending, **what))

    def _step(self) -> None:
        """Handle what has arrived, then (once nothing more is due) process the newest frame."""
        t = self.world.clock.now
        frame_s = self._next_index / self.fps
        now = t
        while self._inbox and self._inbox[0].at <= now:
            self._handle(heapq.heappop(self._inbox))
            now = max(self._free_s, frame_s)
        if now > t:  # the device was busy with replies: more may have arrived by now
            self.world.clock.at(now, _DEVICE, self._step)
            return
        self._process(now)

    def _handle(self, entry: _Inbound) -> None:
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
                accept_ms = pipeline.accept_reply(entry.pending.step, entry.reply)
            self.recorder.busy(start, accept_ms / 1e3)
            self._free_s = start + accept_ms / 1e3
            self.recorder.server_id = (
                "on-device" if entry.reply is None else entry.reply.server_id
            )
            pipeline.answered(
                rtt_ms=(entry.at - entry.pending.sent_s) * 1e3,
                bytes_up=entry.pending.bytes_up, bytes_down=entry.bytes_down,
            )  # fmt: skip
        pipeline.end_offload()

    def _process(self, now: float) -> None:
        newest = min(int(now * self.fps + 1e-9), self.total - 1)
        self.pipeline.dropped(newest - self._next_index)
        step = self.pipeline.process(self.source.frame(newest))
        cost = step.device_ms / 1e3  # tracking and signals: the camera and scoring are free
        self.recorder.busy(now, cost)
        self._free_s = now + cost
        self._next_index = newest + 1
        if step.send:
            self._offload(step)
        if self._next_index < self.total:
            self.world.clock.at(
                max(self._free_s, self._next_index / self.fps), _DEVICE, self._step
            )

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
        built = pipeline.encode(
            step, capture_time_s=WALL_CLOCK_BASE_S + step.frame.index / self.fps,
            now_s=self._free_s,
        )  # fmt: skip
        self.recorder.busy(self._free_s, built.prepare_ms / 1e3)
        self._free_s += built.prepare_ms / 1e3
        sent_s = at_s = self._free_s
        if server_id not in self._greeted:  # the first request to a server greets it first
            at_s = self.link.send(self.link.down, self.link.send(self.link.up, at_s, HELLO_BYTES),
                                  HELLO_BYTES)  # fmt: skip
            self._greeted.add(server_id)
        payload = encode_request(
            service=SERVICE_SEGMENTATION, method=METHOD_INFER, request_id=ENVELOPE_REQUEST_ID,
            timeout_ms=self.config.request_timeout_s * 1e3, message=built.request,
        )  # fmt: skip
        arrived_s = self.link.send(self.link.up, at_s, len(payload))
        pending = _Pending(step, sent_s, sent_s + self.config.request_timeout_s, len(payload))
        edge = self.world.edges[server_id]
        clock = self.world.clock
        clock.at(arrived_s, _DELIVER, lambda: edge.arrive(self, pending, built.request))
        clock.at(
            pending.deadline_s, _DELIVER,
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
        pending = _Pending(step, sent_s, float("inf"), 0)
        self.receive(self._accelerator_free_s, pending, masks=masks)


@dataclass
class EdgeCounters:
    """What one simulated server measured: busy model time (ms), queue depth seen by each
    arriving request, requests per batch, and replies by status."""

    busy_ms: float = 0.0
    queue_depths: list[int] = field(default_factory=list)
    batch_sizes: Counter[int] = field(default_factory=Counter)
    statuses: Counter[str] = field(default_factory=Counter)


class TruthOracle:
    """The ground-truth oracle of a simulated field: it answers a frame with the instances of
    the ground truth the device rendered with that frame (``expect`` hands them over when the
    request arrives), so the edge does not render the device's scene a second time. What
    ``OracleSegmenter`` answers, without opening any source."""

    name = "oracle"

    def __init__(self, class_names: tuple[str, ...]) -> None:
        self.class_names = class_names
        # (source, frame) -> its truth and the requests expecting it (devices may share a scene)
        self._truths: dict[tuple[str, int], tuple[GroundTruth, int]] = {}

    def expect(self, source_ref: str, frame_id: int, truth: GroundTruth) -> None:
        """A request for that frame is queued: keep its truth until it is segmented."""
        key = (source_ref, frame_id)
        self._truths[key] = (truth, self._truths.get(key, (truth, 0))[1] + 1)

    def forget(self, source_ref: str, frame_id: int) -> None:
        """A request for that frame will not be segmented (it expired in the queue)."""
        self._take((source_ref, frame_id))

    def _take(self, key: tuple[str, int]) -> GroundTruth | None:
        entry = self._truths.get(key)
        if entry is None:
            return None
        truth, count = entry
        if count > 1:
            self._truths[key] = (truth, count - 1)
        else:
            del self._truths[key]
        return truth

    def segment(self, tasks: Sequence[SegmentationTask]) -> list[list[Detection]]:
        results = []
        for task in tasks:
            truth = self._take((task.source_ref, task.frame_id))
            if truth is None:
                raise SegmenterError("source_ref: is not open on this server")
            results.append([
                Detection(class_id=int(truth.classes[i]), score=1.0, mask=truth.mask(i))
                for i in sorted(truth.classes) if truth.mask(i).any()
            ])  # fmt: skip
        return results


class FieldEdge:
    """One simulated edge server (see the module docstring)."""

    def __init__(self, server_id: str, config: FieldConfig, world: FieldWorld) -> None:
        self.server_id = server_id
        self.world = world
        self.config = config
        spec = config.server
        self.scheduler: BatchScheduler[tuple[FieldDevice, _Pending, InferRequest]] = (
            BatchScheduler(
                max_batch=spec.max_batch, max_wait_ms=spec.max_wait_ms,
                queue_capacity=spec.queue_capacity, order=spec.order,
            )
        )  # fmt: skip
        self.rate_limiter = (
            None
            if spec.rate_limit_per_s is None
            else RateLimiter(rate_per_s=spec.rate_limit_per_s, burst=spec.rate_limit_burst,
                             clock=lambda: world.clock.now)  # fmt: skip
        )
        self.oracle = TruthOracle(SegmenterConfig().oracle_class_names)
        self.inference = BatchInference(self.oracle, contour_epsilon_px=1.0)
        self.counters = EdgeCounters()
        self.in_flight = 0
        self._close_token = 0
        self._close_at: float | None = None

    @property
    def load(self) -> float:
        """(queue depth + in flight) / queue capacity, as the live server's Stats give it."""
        return (len(self.scheduler) + self.in_flight) / self.scheduler.queue_capacity

    def arrive(self, device: FieldDevice, pending: _Pending, request: InferRequest) -> None:
        """A request reached the server: admission, then the queue."""
        now = self.world.clock.now
        if self.rate_limiter is not None and not self.rate_limiter.allow(request.client_id):
            self._refuse(device, pending, StatusCode.RESOURCE_EXHAUSTED, "rate limit")
            return
        try:
            check_image_header(request.image)
        except ImageHeaderError as error:
            self._refuse(device, pending, StatusCode.INVALID_ARGUMENT, str(error))
            return
        try:
            self.scheduler.offer(
                (device, pending, request), client=request.client_id, now=now,
                timeout_s=self.config.request_timeout_s,
            )  # fmt: skip
        except QueueFull as error:
            self._refuse(device, pending, StatusCode.RESOURCE_EXHAUSTED, str(error))
            return
        if pending.step.frame.truth is not None:
            self.oracle.expect(request.source_ref, request.frame_id, pending.step.frame.truth)
        self.counters.queue_depths.append(len(self.scheduler))
        self._kick()

    def _kick(self) -> None:
        """The model is free: open a batch, and (re)schedule its close."""
        if self.in_flight:
            return
        now = self.world.clock.now
        self.scheduler.open(now)
        closes_at = self.scheduler.closes_at()
        if closes_at is None or closes_at == self._close_at:
            return
        self._close_token += 1
        token, self._close_at = self._close_token, closes_at
        self.world.clock.at(max(now, closes_at), _SERVER, lambda: self._close(token))

    def _close(self, token: int) -> None:
        if token != self._close_token:  # superseded: the batch filled up and closed earlier
            return
        self._close_at = None
        now = self.world.clock.now
        live, expired = self.scheduler.take(now)
        for ticket in expired:
            device, pending, request = ticket.item
            self.oracle.forget(request.source_ref, request.frame_id)
            self._refuse(device, pending, StatusCode.DEADLINE_EXCEEDED, "deadline passed")
        if not live:
            self._kick()
            return
        outcomes = self.inference([ticket.item[2] for ticket in live])
        model_ms = self.config.edge.batch_ms(len(live), accelerated=self.config.system.accelerated)
        self.in_flight = len(live)
        self.counters.busy_ms += model_ms
        self.counters.batch_sizes[len(live)] += 1
        self.world.clock.at(
            now + model_ms / 1e3, _SERVER, lambda: self._done(live, outcomes, model_ms, now)
        )

    def _done(
        self,
        live: list[Ticket[tuple[FieldDevice, _Pending, InferRequest]]],
        outcomes: Sequence[InferenceResult | RequestFailed],
        model_ms: float,
        started: float,
    ) -> None:
        self.in_flight = 0
        now = self.world.clock.now
        for ticket, outcome in zip(live, outcomes, strict=True):
            device, pending, request = ticket.item
            if isinstance(outcome, RequestFailed):
                self._refuse(device, pending, outcome.status, outcome.detail)
                continue
            reply = InferReply(
                frame_id=request.frame_id, server_id=self.server_id, instances=outcome.instances,
                timings=ServerTimings(queued_ms=(started - ticket.enqueued) * 1e3,
                                      decode_ms=outcome.decode_ms, model_ms=model_ms,
                                      encode_ms=outcome.encode_ms, batch_size=len(live)),
            )  # fmt: skip
            size = len(encode_reply(request_id=ENVELOPE_REQUEST_ID, status=StatusCode.OK,
                                    message=reply))  # fmt: skip
            self.counters.statuses[StatusCode.OK.name] += 1
            back_s = device.link.send(device.link.down, now, size)
            if back_s <= pending.deadline_s:  # later, the device has timed out already
                device.receive(back_s, pending, reply=reply, bytes_down=size)
        self._kick()

    def _refuse(
        self, device: FieldDevice, pending: _Pending, status: StatusCode, detail: str
    ) -> None:
        now = self.world.clock.now
        self.counters.statuses[status.name] += 1
        size = len(encode_reply(request_id=ENVELOPE_REQUEST_ID, status=status, detail=detail))
        back_s = device.link.send(device.link.down, now, size)
        if back_s <= pending.deadline_s:
            device.receive(back_s, pending, status=status.name, bytes_down=size)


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
            self.clock.at(n * period, _SERVER, self._publish)
        self.clock.run(end)
        for device in self.devices:
            if device.stream is not None:
                device.stream.close()

    def _publish(self) -> None:
        for sid, edge in self.edges.items():
            self.directory.loads[sid] = edge.load
