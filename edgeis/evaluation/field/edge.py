"""A simulated edge server of the field: the live server's admission and ``BatchScheduler`` on
the virtual clock, a cost model's time, and behind ``BatchInference`` either the ground-truth
oracle (every frame answered with its truth, whatever its coding) or the server's own Mask R-CNN
run on the frame the device encoded (``EdgeModel``: what the coding, the send size and the
device's priors cost the model's accuracy, which the oracle cannot show)."""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import TYPE_CHECKING, Any

from edgeis.datasets import GroundTruth
from edgeis.evaluation.field.clock import SERVER
from edgeis.evaluation.field.device import ENVELOPE_REQUEST_ID, FieldDevice, Pending
from edgeis.protocol import InferRequest, StatusCode, encode_reply
from edgeis.server.config import SegmenterConfig, ServerConfig
from edgeis.server.imageguard import ImageHeaderError, check_image_header
from edgeis.server.inference import BatchInference, InferenceResult, RequestFailed, infer_reply
from edgeis.server.models.resize import BUNDLED_INPUT_SIDES
from edgeis.server.ratelimit import RateLimiter
from edgeis.server.scheduling import ORDERS, BatchScheduler, QueueFull, Ticket
from edgeis.server.search import FullSearchPolicy
from edgeis.server.segmenters import (
    Detection,
    SegmentationTask,
    Segmenter,
    SegmenterError,
    build_segmenter,
)
from edgeis.server.segmenters.oracle import truth_masks

if TYPE_CHECKING:
    from edgeis.evaluation.field.engine import FieldConfig, FieldWorld


ORACLE_ORDER = "oracle"
DEVICE_SIGNAL_ORDERS: dict[str, float] = {"new-content": 0.0, "new-content-age": 0.5}
"""Orders by what a device knows of its own error (``DeviceSignalScheduler``), by name: the
weight of its masks' age, per s."""
FIELD_ORDERS: tuple[str, ...] = (*ORDERS, ORACLE_ORDER, *DEVICE_SIGNAL_ORDERS)
"""The server's orders and the field's own evaluation orders."""

Queued = tuple[FieldDevice, Pending, InferRequest]


class ShortfallScheduler(BatchScheduler[Queued]):
    """The ``oracle`` order, an evaluation tool no server can run: the request of the device
    whose shown masks score lowest against the ground truth now goes first (ties in arrival
    order), greedy by what a result would bring. It sees what neither a server nor a device
    can (the truth), so what it gains over ``arrival`` is the reference for what any order
    computed from the requests could hope to gain."""

    def rank(self, ticket: Ticket[Queued]) -> tuple[float, int]:
        return (ticket.item[0].shown_iou(), ticket.seq)


class DeviceSignalScheduler(BatchScheduler[Queued]):
    """The ``new-content`` and ``new-content-age`` orders, evaluation tools: the request of
    the device whose own signals say it is worst off goes first (``FieldDevice.own_need``:
    new-content share plus a weight x its masks' age), ties in arrival order. They stand for
    an order a device could steer by sending that estimate with its requests."""

    def __init__(self, *, age_weight_per_s: float, **settings: Any) -> None:
        super().__init__(**settings)
        self.age_weight_per_s = age_weight_per_s

    def rank(self, ticket: Ticket[Queued]) -> tuple[float, int]:
        return (-ticket.item[0].own_need(self.age_weight_per_s), ticket.seq)


def build_scheduler(spec: EdgeSpec) -> BatchScheduler[Queued]:
    """The scheduler of ``spec.order``: the server's own, or an evaluation order's."""
    settings = {"max_batch": spec.max_batch, "max_wait_ms": spec.max_wait_ms,
                "queue_capacity": spec.queue_capacity}  # fmt: skip
    if spec.order == ORACLE_ORDER:
        return ShortfallScheduler(order="arrival", **settings)
    if spec.order in DEVICE_SIGNAL_ORDERS:
        weight = DEVICE_SIGNAL_ORDERS[spec.order]
        return DeviceSignalScheduler(age_weight_per_s=weight, order="arrival", **settings)
    return BatchScheduler(order=spec.order, **settings)


@dataclass(frozen=True, kw_only=True)
class EdgeSpec:
    """The edge servers' settings, by ``ServerConfig``'s names and with its defaults: batching,
    queue, order, the per-client rate limit (None = off), how often servers publish their
    load, s, and the model's input resize they say they have (HelloReply), the bundled
    model's."""

    max_batch: int = ServerConfig.max_batch
    max_wait_ms: float = ServerConfig.max_wait_ms
    queue_capacity: int = ServerConfig.queue_capacity
    order: str = ServerConfig.scheduling
    rate_limit_per_s: float | None = ServerConfig.rate_limit_per_s
    rate_limit_burst: float = ServerConfig.rate_limit_burst
    stats_period_s: float = ServerConfig.stats_period_s
    input_sides: tuple[int, int] = BUNDLED_INPUT_SIDES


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

    def __init__(self, class_names: tuple[str, ...], input_sides: tuple[int, int]) -> None:
        self.class_names = class_names
        self.input_sides = input_sides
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
            results.append(truth_masks(truth, task, self.input_sides))
        return results


@dataclass(frozen=True, kw_only=True)
class EdgeModel:
    """The edge's Mask R-CNN in place of the ground-truth oracle: ``segmenter`` names the
    checkpoint and its settings as the server's (``SegmenterConfig``; its ``accelerate`` is
    replaced by each system's, and the server's full-search policy runs with it). The model's
    time on the virtual clock stays the cost model's; its wall time only makes the run slower."""

    segmenter: SegmenterConfig = field(default_factory=SegmenterConfig)

    def __post_init__(self) -> None:
        if self.segmenter.name != "maskrcnn":
            raise ValueError(f"an edge model is a Mask R-CNN, not {self.segmenter.name!r}")

    def describe(self) -> str:
        """The model in the results' words: ``maskrcnn:<checkpoint>`` (``bundled``: the
        package's own)."""
        weights = self.segmenter.weights
        return f"maskrcnn:{'bundled' if weights is None else weights}"

    def build(self, accelerated: bool) -> Segmenter:
        """The segmenter for a system that is (not) ``accelerated``, loaded once per process."""
        return _load_model(replace(self.segmenter, accelerate=accelerated))


@lru_cache(maxsize=2)  # a stock and an accelerated model: every run of an evaluation shares them
def _load_model(config: SegmenterConfig) -> Segmenter:
    return build_segmenter(config)


class FieldEdge:
    """One simulated edge server (see the module docstring)."""

    def __init__(self, server_id: str, config: FieldConfig, world: FieldWorld) -> None:
        self.server_id = server_id
        self.world = world
        self.config = config
        spec = config.server
        self.scheduler = build_scheduler(spec)
        self.rate_limiter = (
            None
            if spec.rate_limit_per_s is None
            else RateLimiter(
                rate_per_s=spec.rate_limit_per_s,
                burst=spec.rate_limit_burst,
                clock=lambda: world.clock.now,
            )
        )
        accelerated = config.system.accelerated
        self.oracle: TruthOracle | None = None
        if config.model is None:
            self.oracle = TruthOracle(SegmenterConfig().oracle_class_names, spec.input_sides)
            self.inference = BatchInference(self.oracle, contour_epsilon_px=1.0)
            self._input_sides = spec.input_sides
        else:
            model = config.model.build(accelerated)
            self.inference = BatchInference(
                model, contour_epsilon_px=1.0,
                full_search=FullSearchPolicy(ServerConfig().full_search) if accelerated else None,
            )  # fmt: skip
            self._input_sides = model.input_sides
        self.counters = EdgeCounters()
        self.in_flight = 0
        self._close_token = 0
        self._close_at: float | None = None

    @property
    def input_sides(self) -> tuple[int, int]:
        """The model's input resize this server says it has (its HelloReply's)."""
        return self._input_sides

    @property
    def load(self) -> float:
        """(queue depth + in flight) / queue capacity, as the live server's Stats give it."""
        return (len(self.scheduler) + self.in_flight) / self.scheduler.queue_capacity

    def arrive(self, device: FieldDevice, pending: Pending, request: InferRequest) -> None:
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
        if self.oracle is not None and pending.step.frame.truth is not None:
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
        self.world.clock.at(max(now, closes_at), SERVER, lambda: self._close(token))

    def _close(self, token: int) -> None:
        if token != self._close_token:  # superseded: the batch filled up and closed earlier
            return
        self._close_at = None
        now = self.world.clock.now
        live, expired = self.scheduler.take(now)
        for ticket in expired:
            device, pending, request = ticket.item
            if self.oracle is not None:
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
            now + model_ms / 1e3, SERVER, lambda: self._done(live, outcomes, model_ms, now)
        )

    def _done(
        self,
        live: list[Ticket[Queued]],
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
            reply = infer_reply(  # the virtual clock's times: the model's, and no other
                request, replace(outcome, decode_ms=0.0, model_ms=model_ms, encode_ms=0.0),
                server_id=self.server_id, queued_ms=(started - ticket.enqueued) * 1e3,
                batch_size=len(live),
            )  # fmt: skip
            size = len(encode_reply(request_id=ENVELOPE_REQUEST_ID, status=StatusCode.OK,
                                    message=reply))  # fmt: skip
            self.counters.statuses[StatusCode.OK.name] += 1
            back_s = device.link.send(device.link.down, now, size)
            if back_s <= pending.deadline_s:  # later, the device has timed out already
                device.receive(back_s, pending, reply=reply, bytes_down=size)
        self._kick()

    def _refuse(
        self, device: FieldDevice, pending: Pending, status: StatusCode, detail: str
    ) -> None:
        now = self.world.clock.now
        self.counters.statuses[status.name] += 1
        size = len(encode_reply(request_id=ENVELOPE_REQUEST_ID, status=status, detail=detail))
        back_s = device.link.send(device.link.down, now, size)
        if back_s <= pending.deadline_s:
            device.receive(back_s, pending, status=status.name, bytes_down=size)
