"""Sim mode: one device and its edge server on a virtual clock, with the live components.

The device is a real ``DeviceClient`` (its tracker, offload policy, region encoder and metrics)
driven step by step instead of by asyncio and zenoh; the edge is the server's real
``BatchInference`` over the ground-truth oracle (decode, contour extraction) with the model's
time taken from an edge profile (``edge_profiles``); the network is netem's ``LinkScheduler``
per direction (seeded, so delays are deterministic). Device steps cost the CPU time the device
thread spent on them here (``DeviceTiming.measured``: ``time.thread_time``, which other
processes on a shared host do not inflate, with OpenCV pinned to that one thread so that all of
the work is counted) or fixed figures. A frame's cost is the tracker's prediction and the
keyframe signals: rendering the synthetic camera frame and scoring it against ground truth are
the harness's work, not the device's. Each request's bytes are those of its real envelope.

Virtual-time rules, mirroring the live device (``edgeis.client.device``): frames arrive at
``i / fps``; the device thread runs one step at a time, so a frame whose predecessor is still
being processed is skipped (the camera keeps only its newest frame); a sent frame is encoded on
the device thread right after it was processed; replies are rasterised on the device thread
when they arrive, before the next frame; the server serves requests one at a time in arrival
order; a request not answered within the client's timeout fails as ``RequestTimeout``.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

import cv2
import numpy as np

from edgeis.client.config import ClientConfig
from edgeis.client.device import Captured, DeviceClient
from edgeis.client.overlay import OverlayWriter
from edgeis.client.report import ClientReport, VirtualSampler
from edgeis.datasets import open_source
from edgeis.evaluation.edge_profiles import EdgeProfile
from edgeis.evaluation.systems import SystemSpec
from edgeis.evaluation.transfer_bound import BOUNDS, TruthLabelled
from edgeis.netem import LinkScheduler, NetworkProfile, resolve_profile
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
from edgeis.server.config import SegmenterConfig
from edgeis.server.inference import BatchInference, RequestFailed
from edgeis.server.segmenters.oracle import OracleSegmenter

T = TypeVar("T")
HELLO_BYTES = 200  # a Hello and its reply: one small packet each way
WALL_CLOCK_BASE_S = 1.7e9  # virtual t = 0 as a wall-clock time, for capture_time_s


@dataclass(frozen=True, kw_only=True)
class DeviceTiming:
    """Device step costs: measured on this machine (``measured``) or fixed, ms.

    process_ms: track a frame and gather its signals; prepare_ms: partition and encode a sent frame;
    accept_ms: rasterise a reply and update the tracker.
    """

    measured: bool = True
    process_ms: float = 10.0
    prepare_ms: float = 5.0
    accept_ms: float = 3.0


@dataclass(frozen=True, kw_only=True)
class SimConfig:
    """One simulated run: ``system`` on ``source`` over ``network`` against ``edge``, s.

    mobile: the device's own model time, for on-device systems (mobile-only); required there.
    """

    system: SystemSpec
    source: str
    network: str
    edge: EdgeProfile
    seconds: float
    seed: int = 0
    timing: DeviceTiming = DeviceTiming()
    mobile: EdgeProfile | None = None
    request_timeout_s: float = 2.0


@dataclass
class _InFlight:
    """A request out (or, on the device, a model run): its reply, or its masks, or neither
    (timed out)."""

    captured: Captured
    sent_s: float
    back_s: float
    reply: InferReply | None
    bytes_up: int
    bytes_down: int
    masks: list[tuple[int, float, np.ndarray]] | None = None


class SimLink:
    """One device's two link directions on virtual time (seeded)."""

    def __init__(self, profile: NetworkProfile, seed: int) -> None:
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


def _timed(
    timing: DeviceTiming, fixed_ms: float, step: Callable[..., T], *args: object
) -> tuple[T, float]:
    """``step(*args)`` and its cost in s: the calling thread's CPU time, or ``fixed_ms``."""
    started = time.thread_time()
    result = step(*args)
    elapsed = time.thread_time() - started
    return result, (elapsed if timing.measured else fixed_ms / 1e3)


class SimulatedDevice:
    """Runs one ``SimConfig`` to a ``ClientReport`` (run once)."""

    def __init__(self, config: SimConfig) -> None:
        self.config = config
        system = config.system
        names = SegmenterConfig().oracle_class_names
        on_device = None
        if system.on_device:  # the oracle's accuracy, the mobile profile's time (virtual)
            if config.mobile is None:
                raise ValueError(f"system {system.name!r} runs the model on the device: "
                                 "give the simulation a mobile profile")  # fmt: skip
            on_device = SegmenterConfig(name="oracle", oracle_class_names=names)
        source = open_source(config.source)
        bound = None
        if system.tracker in BOUNDS:  # the ceiling of a transfer, from the ground truth
            bound = TruthLabelled(BOUNDS[system.tracker](source))
        client = ClientConfig(
            client_id="sim-device", source=config.source, tracker=system.tracker,
            policy=system.policy, codec=system.codec, network=config.network,
            network_seed=config.seed, request_timeout_s=config.request_timeout_s,
            on_device=on_device,
        )  # fmt: skip
        self.device = DeviceClient(client, source=source, tracker=bound)
        self.device.step_clock = time.thread_time  # CPU time: a shared host does not inflate it
        cv2.setNumThreads(1)  # thread_time counts one thread: keep OpenCV's work on it
        self.device.recorder.resources = VirtualSampler()  # busy share of each virtual second
        self.link = SimLink(resolve_profile(config.network), config.seed)
        self.edge = BatchInference(OracleSegmenter(class_names=names), contour_epsilon_px=1.0)
        if config.mobile is not None and system.on_device:
            self.model_s = config.mobile.latency_ms(accelerated=False) / 1e3
        else:
            self.model_s = config.edge.latency_ms(accelerated=system.accelerated) / 1e3
        self._writer = OverlayWriter(video_path=None, png_dir=None, fps=self.device.fps)
        self._device_free_s = 0.0
        self._server_free_s = 0.0
        self._greeted = False
        self._in_flight: deque[_InFlight] = deque()

    def run(self) -> ClientReport:
        """Simulate ``config.seconds`` (at most the source's length) and report."""
        device = self.device
        fps = device.fps
        duration = min(self.config.seconds, len(device.source) / fps)
        total = int(duration * fps)
        next_index = 0
        while next_index < total:
            now = max(self._device_free_s, next_index / fps)
            now = self._accept_replies(now, next_index / fps)
            newest = min(int(now * fps + 1e-9), total - 1)
            device.recorder.dropped += newest - next_index
            captured = device.process_frame(newest, self._writer)
            cost = (
                captured.device_ms / 1e3  # tracking and signals: the camera and scoring are free
                if self.config.timing.measured
                else self.config.timing.process_ms / 1e3
            )
            device.recorder.busy(now, cost)
            if not self.config.timing.measured:  # report the modelled cost, not this host's
                device.recorder.device_ms.replace_last(self.config.timing.process_ms)
            self._device_free_s = now + cost
            next_index = newest + 1
            if device.policy.should_send(newest, captured.signals):
                self._offload(captured)
        device.recorder.server_id = "sim-edge"
        return device.recorder.report(duration)

    def _accept_replies(self, now: float, frame_s: float) -> float:
        """Handle the replies (and timeouts) due by ``now``; the time the next frame starts."""
        device = self.device
        while self._in_flight and self._in_flight[0].back_s <= now:
            done = self._in_flight.popleft()
            start = max(self._device_free_s, done.back_s)
            if done.reply is None and done.masks is None:
                device.recorder.failed("RequestTimeout")
                self._device_free_s = max(self._device_free_s, done.back_s)
            else:  # an edge reply, or the masks of a model run on the device
                accept, result = (
                    (device.accept_reply, done.reply)
                    if done.masks is None
                    else (device.accept_masks, done.masks)
                )
                _, cost = _timed(
                    self.config.timing, self.config.timing.accept_ms, accept, done.captured, result
                )
                device.recorder.busy(start, cost)
                self._device_free_s = start + cost
                device.recorder.answered(
                    (done.back_s - done.sent_s) * 1e3, done.bytes_up, done.bytes_down
                )
            device.policy.finished()
            now = max(self._device_free_s, frame_s)
        return now

    def _offload(self, captured: Captured) -> None:
        device = self.device
        device.policy.sent()
        device.recorder.offloads_sent += 1
        if device.on_device is not None:
            self._run_on_device(captured)
            return
        offload, cost = _timed(
            self.config.timing, self.config.timing.prepare_ms, device.prepare_offload, captured
        )
        device.recorder.busy(self._device_free_s, cost)
        self._device_free_s += cost
        sent_s = self._device_free_s
        at_s = sent_s
        if not self._greeted:  # the first request of a session greets the server first
            at_s = self.link.send(self.link.down, self.link.send(self.link.up, at_s, HELLO_BYTES),
                                  HELLO_BYTES)  # fmt: skip
            self._greeted = True
        frame = captured.frame
        request = InferRequest(
            client_id=device.config.client_id, frame_id=frame.index,
            capture_time_s=WALL_CLOCK_BASE_S + frame.index / device.fps, image=offload.image,
            priors=offload.priors, new_content_boxes=offload.new_content_boxes,
            source_ref=device.source.ref,
        )  # fmt: skip
        payload = encode_request(
            service=SERVICE_SEGMENTATION, method=METHOD_INFER, request_id=1,
            timeout_ms=self.config.request_timeout_s * 1e3, message=request,
        )  # fmt: skip
        arrived_s = self.link.send(self.link.up, at_s, len(payload))
        start_s = max(arrived_s, self._server_free_s)
        self._server_free_s = start_s + self.model_s
        reply, reply_bytes = self._serve(request, queued_ms=(start_s - arrived_s) * 1e3)
        back_s = self.link.send(self.link.down, self._server_free_s, reply_bytes)
        deadline_s = sent_s + self.config.request_timeout_s
        if back_s > deadline_s:
            self._in_flight.append(_InFlight(captured, sent_s, deadline_s, None, len(payload), 0))
        else:
            self._in_flight.append(
                _InFlight(captured, sent_s, back_s, reply, len(payload), reply_bytes)
            )

    def _run_on_device(self, captured: Captured) -> None:
        """Mobile-only: the device's accelerator runs the model on ``captured`` (one frame at a
        time, as the edge would) with no network; its masks land when it is done."""
        assert self.device.on_device is not None
        sent_s = self._device_free_s
        start_s = max(sent_s, self._server_free_s)
        self._server_free_s = start_s + self.model_s
        masks = self.device.on_device.segment(captured.frame).found
        self._in_flight.append(
            _InFlight(captured, sent_s, self._server_free_s, None, 0, 0, masks=masks)
        )

    def _serve(self, request: InferRequest, *, queued_ms: float) -> tuple[InferReply, int]:
        """The server's reply to ``request`` and its size in bytes."""
        (result,) = self.edge([request])
        if isinstance(result, RequestFailed):
            raise RuntimeError(f"the simulated edge refused frame {request.frame_id}: {result}")
        reply = InferReply(
            frame_id=request.frame_id, server_id="sim-edge", instances=result.instances,
            timings=ServerTimings(queued_ms=queued_ms, decode_ms=result.decode_ms,
                                  model_ms=self.model_s * 1e3, encode_ms=result.encode_ms,
                                  batch_size=1),
        )  # fmt: skip
        data = encode_reply(request_id=1, status=StatusCode.OK, message=reply)
        return reply, len(data)


def simulate(config: SimConfig) -> ClientReport:
    """Run one simulated device (see the module docstring) and return its report."""
    return SimulatedDevice(config).run()
