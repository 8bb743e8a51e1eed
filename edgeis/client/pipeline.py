"""The device's core without I/O: frames and replies in, shown masks and requests out.

``DevicePipeline`` is what a device does between its camera, its network and its screen, as a
plain object (h11's pattern applied to the device): no asyncio, zenoh, threads or wall clock
inside. Its drivers decide when each step runs and on which thread: the live device
(``edgeis.client.device``: asyncio, zenoh, netem, a device thread), the simulation of one device
(``edgeis.evaluation.sim``) and of a field of them (``edgeis.evaluation.field``), both on a
virtual clock, and the tests. A step's device cost comes from an injected ``CostMeter``
(wall time live, the thread's CPU time or fixed figures in a simulation), never from a clock
read inside.

The steps, in the order a driver calls them:

1. ``process(frame)``: the tracker predicts the frame's masks, the keyframe signals are
   gathered and the offload policy decides whether this frame should go (``FrameStep.send``);
   observers see the frame (``FrameShown``): scoring against ground truth, the per-frame trace,
   the overlay are observers, not steps.
2. ``begin_offload(step)``: the driver is sending the frame (the policy's slot is taken).
3. ``encode(step, capture_time_s=..., now_s=..., model_input=...)``: region partition, frame
   encoding and priors (paper V), as the ``InferRequest`` to send; observers see it
   (``RequestBuilt``). With ``send_size`` "model", and with "auto" before the first reply and
   while the uplink meter (``edgeis.client.uplink``) finds a captured frame's upload longer than
   a model call, the frame goes at the size the server's model resizes it to (``model_input``,
   from its HelloReply): the partition, priors and boxes are drawn at that size, and the
   request asks for the reply at the camera's (``InferRequest.result_width``), which the model
   draws as precisely as on the captured frame. With "auto" a frame that would still take
   longer to go up than a model call is coded again at the thin-link qualities
   (``EncodingConfig.thin``; tiled codecs).
4. ``accept_reply(step, reply, request)`` (or ``accept_masks`` for a model run on the device):
   stable instance ids, then the tracker's update; observers see it (``ResultApplied``).
5. ``answered(...)`` (its round trip and bytes feed the uplink meter, less the link's latency
   that ``greeted(rtt_ms=...)`` gave from the Hello's round trip) or ``failed(reason)``,
   then ``end_offload()`` (the slot is given back).

Pacing (``pacing`` > 0): a device paces its sends so that its requests wait about ``pacing``
model calls in the server's queue. A reply says how long its request waited
(``ServerTimings.queued_ms``) and how long the model took (``model_ms``); after each, the hold
between the reply and the next send moves by ``PACING_GAIN`` of the difference between that wait
and the target (integral control, kept within 0 and ``MAX_PACE_S``), in whole frames rounded
down. A device alone never waits and so never holds. Devices sharing a busy edge send each frame
about when the server will be free for it, so the frame a result answers is newer, while a
request still waits to keep the model busy.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol, TypeVar

import cv2
import numpy as np

from edgeis.camera import CameraIntrinsics
from edgeis.client.config import SEND_AUTO, SEND_CAPTURED, SEND_MODEL, SEND_SIZES, ClientConfig
from edgeis.client.identity import InstanceIdentity
from edgeis.client.interfaces import MaskTracker, TrackedMask, TransferMethod
from edgeis.client.keyframes import KeyframeSignals, OffloadPolicy, build_policy, frame_signals
from edgeis.client.on_device import OnDeviceModel
from edgeis.client.report import ClientRecorder
from edgeis.client.trackers import build_tracker
from edgeis.client.uplink import UplinkMeter
from edgeis.datasets import Frame
from edgeis.encoding.config import EncodingConfig
from edgeis.encoding.encoders import FrameEncoder, build_encoder
from edgeis.encoding.partition import RegionObject, new_content_boxes, partition_tiles
from edgeis.encoding.replies import prior_for
from edgeis.encoding.tiled import TILED_CODECS
from edgeis.masks import resized_mask, rings_to_mask
from edgeis.protocol import (
    Hello,
    InferReply,
    InferRequest,
    RegionLayout,
    full_frame_box,
    input_size,
)
from edgeis.protocol.limits import MAX_INSTANCES

T = TypeVar("T")

STEP_PROCESS = "process"
STEP_PREPARE = "prepare"
STEP_ACCEPT = "accept"

PACING_GAIN = 0.5
"""The share of a reply's queue-wait error (its wait less the target) that the pacing hold
moves by: integral control, half a step so that devices sharing an edge do not overshoot."""
MAX_PACE_S = 2.0
"""The longest hold pacing puts between a reply and the next send, s."""


class CostMeter(Protocol):
    """Runs one device step and says what it cost the device, ms."""

    def run(self, step: str, work: Callable[[], T]) -> tuple[T, float]: ...


class MeasuredCost:
    """A step costs what ``clock`` (s) advanced while it ran: ``time.perf_counter`` live,
    ``time.thread_time`` in a simulation (the device thread's CPU time, which other processes
    on a shared host do not inflate)."""

    def __init__(self, clock: Callable[[], float] = time.perf_counter) -> None:
        self._clock = clock

    def run(self, step: str, work: Callable[[], T]) -> tuple[T, float]:
        started = self._clock()
        result = work()
        return result, (self._clock() - started) * 1e3


@dataclass(frozen=True, kw_only=True)
class FixedCost:
    """Each step costs a stated figure, ms, whatever it took here (a deterministic run):
    process (track a frame, gather its signals), prepare (partition and encode a sent frame),
    accept (rasterise a reply, update the tracker)."""

    process_ms: float = 10.0
    prepare_ms: float = 5.0
    accept_ms: float = 3.0

    def run(self, step: str, work: Callable[[], T]) -> tuple[T, float]:
        costs = {STEP_PROCESS: self.process_ms, STEP_PREPARE: self.prepare_ms,
                 STEP_ACCEPT: self.accept_ms}  # fmt: skip
        return work(), costs[step]


@dataclass(frozen=True)
class FrameStep:
    """A processed camera frame: the masks shown on it, its keyframe signals, the device time
    they took (ms; camera and scoring excluded), and whether the policy would send it."""

    frame: Frame
    shown: list[TrackedMask]
    signals: KeyframeSignals
    device_ms: float = 0.0
    send: bool = False


@dataclass(frozen=True, kw_only=True)
class FrameShown:
    """What an observer sees of a processed frame. capture_s: s from the run's start;
    mask_age_ms: age of the oldest mask shown (None when none is); has_result: whether an edge
    result had come by then."""

    step: FrameStep
    capture_s: float
    mask_age_ms: float | None
    has_result: bool


@dataclass(frozen=True, kw_only=True)
class RequestBuilt:
    """A request the device is about to send, built at ``now_s`` (the driver's clock, s from
    the run's start); ``prepare_ms``: the device time its encoding took."""

    request: InferRequest
    now_s: float
    prepare_ms: float


@dataclass(frozen=True, kw_only=True)
class ResultApplied:
    """An edge (or on-device) result handed to the tracker: the frame it was computed on, the
    newest frame processed when it landed, and how many instances it held."""

    frame_index: int
    after_frame: int
    instances: int


class PipelineObserver:
    """Watches a pipeline; every hook does nothing unless overridden."""

    def frame_shown(self, event: FrameShown) -> None:
        """A frame was processed (before the policy's decision is acted on)."""

    def request_built(self, event: RequestBuilt) -> None:
        """A request was encoded and is about to be sent."""

    def result_applied(self, event: ResultApplied) -> None:
        """A result reached the tracker."""


def device_hello(
    client_id: str, intrinsics: CameraIntrinsics, *, fps: float, tracker: str
) -> Hello:
    """The Hello a device greets a server with: its camera and capture rate."""
    k = intrinsics
    return Hello(
        client_id=client_id, fx=k.fx, fy=k.fy, cx=k.cx, cy=k.cy, width=k.width, height=k.height,
        fps=fps, capabilities=(tracker,),
    )  # fmt: skip


class DevicePipeline:
    """One device's tracker, offload policy, region encoder and measurements (see the module
    docstring for the steps)."""

    def __init__(
        self,
        *,
        client_id: str,
        fps: float,
        source_ref: str,
        tracker: MaskTracker,
        policy: OffloadPolicy,
        encoder: FrameEncoder,
        encoding: EncodingConfig,
        cost: CostMeter,
        recorder: ClientRecorder | None = None,
        on_device: OnDeviceModel | None = None,
        observers: Sequence[PipelineObserver] = (),
        pacing: float = 0.0,
        send_size: str = SEND_CAPTURED,
    ) -> None:
        if pacing < 0:
            raise ValueError(f"pacing must be >= 0, got {pacing}")
        if send_size not in SEND_SIZES:
            raise ValueError(f"send_size must be one of {SEND_SIZES}, got {send_size!r}")
        self.send_size = send_size
        self.uplink = UplinkMeter()  # send_size "auto": whether frames go small, and thin
        # "auto": a frame still too slow to go up is coded again, at the thin-link qualities
        self.thin_encoder = (
            build_encoder(encoder.name, encoding.thin())
            if send_size == SEND_AUTO and encoder.name in TILED_CODECS
            else None
        )
        self._answering: tuple[float, float] | None = None  # accept_reply -> answered
        self.client_id = client_id
        self.pacing = pacing
        self._hold_until = 0  # no frame before this one is sent (pacing)
        self._pace_s = 0.0  # the hold after each reply, s (pacing)
        self.fps = fps
        self.source_ref = source_ref
        self.tracker = tracker
        self.policy = policy
        self.encoder = encoder
        self.encoding = encoding
        self.cost = cost
        self.recorder = recorder or ClientRecorder(client_id=client_id, tracker=tracker.name)
        self.on_device = on_device
        self.observers: list[PipelineObserver] = list(observers)
        self._identity = InstanceIdentity()
        self._edge_masks: dict[int, np.ndarray] = {}  # of the newest result, by instance id
        self._edge_frame = -1  # frame of the newest result, -1 before the first
        self.last_index = -1  # the newest frame processed

    @classmethod
    def from_config(
        cls,
        config: ClientConfig,
        *,
        fps: float,
        source_ref: str,
        intrinsics: CameraIntrinsics,
        cost: CostMeter,
        tracker: MaskTracker | None = None,
        observers: Sequence[PipelineObserver] = (),
    ) -> DevicePipeline:
        """The pipeline ``config`` describes; ``tracker`` defaults to ``config.tracker`` (the
        simulation's transfer bound is built by its caller)."""
        tracker = tracker if tracker is not None else build_tracker(
            config.tracker, intrinsics=intrinsics, vo=config.vo
        )  # fmt: skip
        return cls(
            client_id=config.client_id,
            fps=fps,
            source_ref=source_ref,
            tracker=tracker,
            policy=build_policy(
                config.policy, max_in_flight=config.max_in_flight, fps=fps, keyframe=config.keyframe
            ),
            encoder=build_encoder(config.codec, config.encoding, quality=config.jpeg_quality),
            encoding=config.encoding,
            cost=cost,
            on_device=(
                None
                if config.on_device is None
                else OnDeviceModel(config.on_device, source_ref=source_ref)
            ),
            observers=observers,
            pacing=config.pacing,
            send_size=config.send_size,
        )

    @property
    def sends_small(self) -> bool:
        """Whether the next frame goes at the model's input size: always with ``send_size``
        "model", never with "captured", and with "auto" until the uplink meter has measured the
        link and while it says a captured frame would take longer to go up than the model takes
        on it (``edgeis.client.uplink``)."""
        if self.send_size == SEND_AUTO:
            return self.uplink.sends_small
        return self.send_size == SEND_MODEL

    @property
    def has_result(self) -> bool:
        """Whether any result has reached the tracker."""
        return self._edge_frame >= 0

    def process(self, frame: Frame) -> FrameStep:
        """Predict ``frame``'s masks, gather its keyframe signals and ask the policy whether it
        should be sent; observers see the frame."""
        index = frame.index

        def work() -> tuple[list[TrackedMask], KeyframeSignals]:
            shown = self.tracker.predict(index, frame.image)
            signals = frame_signals(
                self.tracker, shown, self._edge_masks, edge_result_seen=self.has_result
            )
            return shown, signals

        (shown, signals), device_ms = self.cost.run(STEP_PROCESS, work)
        ages = [index - m.source_frame for m in shown]
        age_ms = (max(ages) * 1e3 / self.fps) if ages else None
        capture_s = index / self.fps
        step = FrameStep(
            frame=frame, shown=shown, signals=signals, device_ms=device_ms,
            send=index >= self._hold_until and self.policy.should_send(index, signals),
        )  # fmt: skip
        self.recorder.frame(device_ms, age_ms, capture_s=capture_s, has_result=self.has_result)
        self.last_index = index
        event = FrameShown(
            step=step, capture_s=capture_s, mask_age_ms=age_ms, has_result=self.has_result
        )
        for observer in self.observers:
            observer.frame_shown(event)
        return step

    def dropped(self, frames: int) -> None:
        """``frames`` camera frames passed while the device was busy (never processed)."""
        self.recorder.dropped += frames

    def begin_offload(self) -> None:
        """A frame is being sent (or run on the device's model): take the policy's slot."""
        self.policy.sent()
        self.recorder.offloads_sent += 1

    def end_offload(self) -> None:
        """The offload begun last is over, answered or not: give the slot back."""
        self.policy.finished()

    def encode(
        self,
        step: FrameStep,
        *,
        capture_time_s: float,
        now_s: float,
        model_input: tuple[int, int] = (0, 0),
    ) -> RequestBuilt:
        """The request for ``step``'s frame: its region layout (tiles classed from the shown
        masks and the new-content features), the encoded frame, one prior per shown object
        and the new-content boxes; a frame without an edge result to build on (the first, or
        one on which the tracker shows none of the last result's objects: tracking was lost)
        is marked new content whole, which asks the server for a full-frame search.
        ``capture_time_s``: the frame's capture, wall-clock s; ``model_input``: the server's
        (input_min_side, input_max_side) from its HelloReply, (0, 0) where it said none."""
        (image, priors, boxes), prepare_ms = self.cost.run(
            STEP_PREPARE, lambda: self._prepare(step, model_input)
        )
        height, width = step.frame.image.shape[:2]
        scaled = (image.width, image.height) != (width, height)
        request = InferRequest(
            client_id=self.client_id,
            frame_id=step.frame.index,
            capture_time_s=capture_time_s,
            image=image,
            priors=priors,
            new_content_boxes=boxes,
            source_ref=self.source_ref,
            result_width=width if scaled else 0,  # a scaled frame's reply: at the camera's size
            result_height=height if scaled else 0,
        )
        event = RequestBuilt(request=request, now_s=now_s, prepare_ms=prepare_ms)
        for observer in self.observers:
            observer.request_built(event)
        return event

    def _prepare(self, step: FrameStep, model_input: tuple[int, int]) -> tuple:
        frame, signals, config = step.frame, step.signals, self.encoding
        height, width = frame.image.shape[:2]
        sides = model_input if self.sends_small else (0, 0)
        size = input_size(width, height, *sides)
        image, masks, new_xy = frame.image, [m.mask for m in step.shown], signals.new_content_xy
        if size != (width, height):  # everything below is drawn at the size sent
            # bilinear, as the model's own resize (what it was trained on): area averaging
            # smooths the frame and costs the model accuracy
            image = cv2.resize(image, size, interpolation=cv2.INTER_LINEAR)
            masks = [resized_mask(mask, *size) for mask in masks]
            scale = np.array([size[0] / width, size[1] / height])
            new_xy = (np.asarray(new_xy, dtype=np.float64) + 0.5) * scale - 0.5
        shape = size[::-1]
        objects = [
            RegionObject(mask=mask, dynamic=not signals.is_static(m.instance_id))
            for m, mask in zip(step.shown, masks, strict=True)
        ]
        tiles = partition_tiles(
            shape, objects, tile_size=config.tile_size, margin_px=config.margin_px,
            new_content_xy=new_xy, min_new_points=config.min_new_points,
        )  # fmt: skip
        layout = RegionLayout(tile_size=config.tile_size, tiles=tiles)
        priors = [
            prior_for(m.instance_id, m.class_id, mask, config.prior_epsilon_px)
            for m, mask in zip(step.shown[:MAX_INSTANCES], masks, strict=False)
        ]
        lost = bool(self._edge_masks) and not step.shown  # the tracker lost every object
        if signals.has_edge_result and not lost:
            boxes = new_content_boxes(tiles, config.tile_size, shape)[:MAX_INSTANCES]
        else:  # the first frame, or tracking was lost: all of it is new
            boxes = [full_frame_box(shape[1], shape[0])]
        payload = self.encoder.encode(image, layout)
        coded = len(payload.data)
        self.uplink.weigh(
            coded_bytes=coded, sent_pixels=size[0] * size[1], captured_pixels=width * height
        )
        if self.thin_encoder is not None and self.uplink.too_slow(coded):
            payload = self.thin_encoder.encode(image, layout)
        return (
            payload,
            tuple(p for p in priors if p is not None),
            tuple(boxes),
        )

    def accept_reply(self, step: FrameStep, reply: InferReply, request: InferRequest) -> float:
        """Rasterise the reply's contours and hand them to the tracker (``accept_masks``); the
        device time it took, ms. ``request``, the one ``reply`` answers, asked for the reply at
        the camera's size (a frame sent smaller asks for it by its result size); ValueError
        for one that did not (a driver pairing a reply with another frame's request)."""
        height, width = step.frame.image.shape[:2]
        if request.result_size() != (width, height):
            drawn = "x".join(map(str, request.result_size()))
            raise ValueError(
                f"frame {request.frame_id}'s reply is drawn at {drawn}, the camera's frame is "
                f"{width}x{height}"
            )

        def work() -> None:
            found = [
                (instance.class_id, instance.score, rings_to_mask(instance.rings, height, width))
                for instance in reply.instances
            ]
            self._apply(step, found)

        _, accept_ms = self.cost.run(STEP_ACCEPT, work)
        timings = reply.timings
        self.recorder.server_model_ms.append(timings.model_ms)
        self.recorder.server_queued_ms.append(timings.queued_ms)
        server_ms = timings.queued_ms + timings.decode_ms + timings.model_ms + timings.encode_ms
        self._answering = (server_ms, timings.model_ms)
        if self.pacing > 0:  # steer the queue wait toward pacing x one model call
            error_s = (reply.timings.queued_ms - self.pacing * reply.timings.model_ms) / 1e3
            self._pace_s = min(MAX_PACE_S, max(0.0, self._pace_s + PACING_GAIN * error_s))
            hold = math.floor(self._pace_s * self.fps)
            self._hold_until = max(self._hold_until, self.last_index + 1 + hold)
        return accept_ms

    def accept_masks(self, step: FrameStep, found: list[tuple[int, float, np.ndarray]]) -> float:
        """Stable ids for ``found`` (class id, score, (H, W) bool mask: a model's result, at the
        edge or on the device) of ``step``'s frame, then the tracker's update; ms it took."""
        _, accept_ms = self.cost.run(STEP_ACCEPT, lambda: self._apply(step, found))
        return accept_ms

    def _apply(self, step: FrameStep, found: list[tuple[int, float, np.ndarray]]) -> None:
        frame = step.frame
        ids = self._identity.assign(
            [mask for _, _, mask in found],
            [class_id for class_id, _, _ in found],
            [(m.instance_id, m.class_id, m.mask) for m in step.shown],
        )
        masks = [
            TrackedMask(
                instance_id=instance_id,
                class_id=class_id,
                score=score,
                mask=mask,
                source_frame=frame.index,
                method=TransferMethod.EDGE,
            )
            for instance_id, (class_id, score, mask) in zip(ids, found, strict=True)
        ]
        self.tracker.update(frame.index, frame.image, masks)
        event = ResultApplied(
            frame_index=frame.index, after_frame=self.last_index, instances=len(masks)
        )
        for observer in self.observers:
            observer.result_applied(event)
        if frame.index >= self._edge_frame:  # an older reply than the one held changes nothing
            self._edge_frame = frame.index
            self._edge_masks = {m.instance_id: m.mask for m in masks}

    def greeted(self, *, rtt_ms: float) -> None:
        """A Hello to a server was answered after ``rtt_ms``: the link's latency, which the
        uplink meter takes out of every reply's round trip."""
        self.uplink.greeted(rtt_ms=rtt_ms)

    def answered(self, *, rtt_ms: float, bytes_up: int, bytes_down: int) -> None:
        """The offload's result came back and was accepted (after ``accept_reply``, whose
        server timings the uplink's estimates take with ``rtt_ms`` and ``bytes_up``)."""
        self.recorder.answered(rtt_ms, bytes_up, bytes_down)
        if self._answering is not None:
            server_ms, model_ms = self._answering
            self._answering = None
            self.uplink.observe(
                rtt_ms=rtt_ms, server_ms=server_ms, model_ms=model_ms, bytes_up=bytes_up
            )

    def failed(self, reason: str) -> None:
        """The offload failed (a status name, a timeout, a transport or codec error)."""
        self._answering = None
        self.recorder.failed(reason)
