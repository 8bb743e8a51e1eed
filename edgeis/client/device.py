"""One device: a paced capture loop, local mask tracking, offloading to the edge, metrics.

Tasks of a device (one asyncio TaskGroup): the capture loop, which takes the camera's newest
frame at the source rate by the clock (frames the device was too busy for are skipped, as a
real camera would drop them), predicts its masks with the tracker, scores them against ground
truth and starts an offload when the policy says so; and one task per request in flight, which
sends the frame and hands the edge's reply to the tracker. Device compute (camera, tracking,
encoding, rasterising replies) runs in the device's own worker thread, in order, so the event
loop only moves bytes.

What a request carries besides the frame (paper V): the frame's region layout (tiles classed
from the shown masks and the tracker's new-content features, ``edgeis.encoding.partition``),
which the region codecs code by; one prior per shown object (its box and contour rings); and
the boxes of the new-content tile groups. The policy (``edgeis.client.policy``) decides which
frames go, from the signals of ``edgeis.client.keyframes``.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
import math
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from edgeis.client.config import ClientConfig
from edgeis.client.discovery import ServerDirectory
from edgeis.client.edge import EdgeError, EdgeStub
from edgeis.client.identity import InstanceIdentity
from edgeis.client.keyframes import KeyframeSignals, frame_signals
from edgeis.client.on_device import OnDeviceModel
from edgeis.client.overlay import OverlayWriter, draw_overlay
from edgeis.client.policy import OffloadPolicy, build_policy
from edgeis.client.report import ClientRecorder, ClientReport
from edgeis.client.trace import FrameTrace
from edgeis.client.tracker import MaskTracker, TrackedMask, build_tracker
from edgeis.codecs import CodecError
from edgeis.datasets import Frame, FrameSource, open_source
from edgeis.datasets.preload import PreloadedSource
from edgeis.encoding.encoders import FrameEncoder, build_encoder
from edgeis.encoding.partition import RegionObject, new_content_boxes, partition_tiles
from edgeis.encoding.replies import prior_for
from edgeis.evaluation.metrics import Prediction, match_instances
from edgeis.masks import rings_to_mask
from edgeis.netem import NetworkProfile, ShapingProxy, resolve_profile
from edgeis.protocol import (
    Hello,
    ImagePayload,
    InferReply,
    InferRequest,
    Prior,
    ProtocolError,
    RegionLayout,
)
from edgeis.protocol.limits import MAX_INSTANCES
from edgeis.transport import AsyncZenoh, TransportError, ZenohSettings
from edgeis.transport.settings import tcp_host_port

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Captured:
    """A processed camera frame: the masks shown on it, the keyframe signals, and the device
    time they took (ms, by ``DeviceClient.step_clock``; camera and scoring excluded)."""

    frame: Frame
    shown: list[TrackedMask]
    signals: KeyframeSignals
    device_ms: float = 0.0


@dataclass(frozen=True)
class Offload:
    """What a request carries besides its ids: the encoded frame, priors, new-content boxes."""

    image: ImagePayload
    priors: tuple[Prior, ...]
    new_content_boxes: tuple[tuple[float, float, float, float], ...]


class DeviceClient:
    """Runs one device against the edge for a while and reports what it measured (run once).

    The recorder is written from the device thread (frames) and the event loop (requests);
    each update is a single append or increment. ``process_frame``, ``prepare_offload`` and
    ``accept_reply`` are the per-step API: ``run`` drives them on the wall clock, the evaluation's
    sim mode on a virtual one.
    """

    def __init__(
        self,
        config: ClientConfig,
        *,
        source: FrameSource | None = None,
        zenoh: AsyncZenoh | None = None,
        tracker: MaskTracker | None = None,
    ) -> None:
        """``source`` and ``zenoh`` default to opening ``config.source`` and ``config.zenoh``;
        ``tracker`` to building ``config.tracker`` (the simulation's transfer bound is built by
        its caller)."""
        self.config = config
        self._zenoh = zenoh
        self.network: NetworkProfile | None = (
            None if config.network == "none" else resolve_profile(config.network)
        )
        if self.network is not None and zenoh is not None:
            raise ValueError("an emulated network needs the device to open its own zenoh session")
        self.source: FrameSource = source if source is not None else open_source(config.source)
        self.fps = config.fps or self.source.fps
        self.tracker: MaskTracker = (
            tracker
            if tracker is not None
            else build_tracker(config.tracker, intrinsics=self.source.intrinsics)
        )
        self.policy: OffloadPolicy = build_policy(
            config.policy, max_in_flight=config.max_in_flight, fps=self.fps,
            keyframe=config.keyframe,
        )  # fmt: skip
        self.encoder: FrameEncoder = build_encoder(
            config.codec, config.encoding, quality=config.jpeg_quality
        )
        self.on_device: OnDeviceModel | None = (
            None
            if config.on_device is None
            else OnDeviceModel(config.on_device, source_ref=self.source.ref)
        )
        self._identity = InstanceIdentity()
        self._edge_masks: dict[int, np.ndarray] = {}  # of the newest edge result, by instance id
        self._edge_frame = -1  # frame of the newest edge result, -1 before the first
        self.recorder = ClientRecorder(client_id=config.client_id, tracker=self.tracker.name)
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix=config.client_id)
        self._model_executor = (
            None
            if self.on_device is None
            else ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"{config.client_id}-model")
        )
        self._greeted: dict[str, int] = {}  # server id -> directory epoch of its Hello
        # Clock of the per-frame device time (s): wall time live; the sim uses the thread's CPU
        # time, which other processes on a shared host do not inflate.
        self.step_clock: Callable[[], float] = time.perf_counter
        self._t0 = 0.0
        self._trace: FrameTrace | None = None
        self._last_index = -1  # the newest frame processed

    async def run(self, seconds: float) -> ClientReport:
        """Capture for ``seconds`` (at most to the end of the source) and report."""
        async with contextlib.AsyncExitStack() as stack:
            if self.config.trace is not None:  # first: a path that cannot be written fails fast
                self._trace = FrameTrace(self.config.trace)
                stack.callback(self._trace.close)  # after the device thread's shutdown below
            directory: ServerDirectory | None = None
            stub: EdgeStub | None = None
            if self.on_device is None:
                directory, stub = await self._connect(stack)
            else:  # mobile-only: no zenoh session, the model on the device
                self.recorder.server_id = "on-device"
            writer = OverlayWriter(
                video_path=self.config.video_out, png_dir=self.config.png_dir, fps=self.fps
            )
            stack.callback(writer.close)
            stack.callback(self._executor.shutdown, wait=True)
            if self._model_executor is not None:
                stack.callback(self._model_executor.shutdown, wait=True)
            duration = min(seconds, len(self.source) / self.fps)
            if self.config.preload:  # on the device thread: the event loop keeps serving
                frames = self.frame_count(duration)
                self.source = await asyncio.get_running_loop().run_in_executor(
                    self._executor, PreloadedSource, self.source, frames
                )
            async with asyncio.TaskGroup() as group:
                await self._capture_loop(duration, group, directory, stub, writer)
            return self.recorder.report(duration)

    async def _connect(self, stack: contextlib.AsyncExitStack) -> tuple[ServerDirectory, EdgeStub]:
        """The zenoh session (closed by ``stack``), the server directory and the edge stub;
        waits for a server unless one is fixed by configuration."""
        zenoh = self._zenoh
        if zenoh is None:
            settings = await self._through_network(stack, self.config.zenoh)
            zenoh = await AsyncZenoh.open(settings)
            stack.push_async_callback(zenoh.close)
        directory = ServerDirectory(zenoh)
        stub = EdgeStub(zenoh, timeout_s=self.config.request_timeout_s)
        if self.config.server_id is None:
            found = await directory.wait_for_server(self.config.server_wait_s)
            if found is None:
                log.warning("%s: no edge server found; tracking locally", self.config.client_id)
        return directory, stub

    async def _through_network(
        self, stack: contextlib.AsyncExitStack, settings: ZenohSettings
    ) -> ZenohSettings:
        """``settings`` re-pointed at an emulated link in front of the first connect endpoint."""
        if self.network is None:
            return settings
        if not settings.connect:
            raise ValueError(
                "--network needs a zenoh connect endpoint to shape (--connect; the endpoints of"
                " a --zenoh-config file are not shaped)"
            )
        host, port = tcp_host_port(settings.connect[0])
        proxy = ShapingProxy(
            target_host=host, target_port=port, profile=self.network, seed=self.config.network_seed
        )
        await stack.enter_async_context(proxy)
        return dataclasses.replace(settings, connect=(f"tcp/127.0.0.1:{proxy.port}",))

    def frame_count(self, duration: float) -> int:
        """Frames captured in ``duration`` s at the source rate: those at times i / fps below
        it (float noise aside, so a whole source's duration gives all of its frames), at least
        one, at most the source's."""
        return min(len(self.source), max(1, math.ceil(duration * self.fps - 1e-6)))

    async def _capture_loop(
        self,
        duration: float,
        group: asyncio.TaskGroup,
        directory: ServerDirectory | None,
        stub: EdgeStub | None,
        writer: OverlayWriter,
    ) -> None:
        """Frames at the source rate until ``duration`` (s); offloads through ``stub`` (both
        None: the model runs on the device, see ``_segment_on_device``)."""
        loop = asyncio.get_running_loop()
        self._t0 = loop.time()
        offloads: set[asyncio.Task[None]] = set()
        next_index = 0
        total = self.frame_count(duration)
        while next_index < total:
            newest = min(int((loop.time() - self._t0) * self.fps), total - 1)
            if newest < next_index:
                await asyncio.sleep(self._t0 + next_index / self.fps - loop.time())
                continue
            self.recorder.dropped += newest - next_index
            captured = await loop.run_in_executor(
                self._executor, self.process_frame, newest, writer
            )
            next_index = newest + 1
            if not self.policy.should_send(newest, captured.signals):
                continue
            if directory is None or stub is None:
                task = group.create_task(self._segment_on_device(captured))
            else:
                server_id = self.config.server_id or directory.choose()
                if server_id is None:
                    self.recorder.no_server += 1
                    continue
                task = group.create_task(self._offload(captured, server_id, stub, directory))
            offloads.add(task)
            task.add_done_callback(offloads.discard)
        for task in offloads:  # the run is over: requests still out are abandoned
            task.cancel()

    def capture_time(self, index: int) -> float:
        """Event-loop time at which camera frame ``index`` was captured."""
        return self._t0 + index / self.fps

    def process_frame(self, index: int, writer: OverlayWriter) -> Captured:
        """Device thread: grab frame ``index``, predict its masks, score and draw them, and
        gather the keyframe signals."""
        frame = self.source.frame(index)
        started = self.step_clock()
        shown = self.tracker.predict(index, frame.image)
        signals = frame_signals(
            self.tracker, shown, self._edge_masks, edge_result_seen=self._edge_frame >= 0
        )
        device_ms = (self.step_clock() - started) * 1e3  # the device's work: not camera, not score
        capture_s = index / self.fps
        ages = [index - m.source_frame for m in shown]
        age_ms = (max(ages) * 1e3 / self.fps) if ages else None
        score = None
        if frame.truth is not None:
            predictions = [Prediction(class_id=m.class_id, mask=m.mask) for m in shown]
            score = match_instances(predictions, frame.truth)
        self.recorder.frame(
            device_ms, age_ms, score, capture_s=capture_s, has_result=self._edge_frame >= 0
        )
        if self._trace is not None:
            self._trace.frame(
                index, capture_s=capture_s, device_ms=device_ms, mask_age_ms=age_ms,
                shown=shown, score=score,
            )  # fmt: skip
        self._last_index = index
        if writer.active:
            writer.write(index, draw_overlay(frame.image, shown, self.source.class_names))
        return Captured(frame=frame, shown=shown, signals=signals, device_ms=device_ms)

    def prepare_offload(self, captured: Captured) -> Offload:
        """Device thread: partition the frame, encode it, and build the priors."""
        frame, signals = captured.frame, captured.signals
        shape = frame.image.shape[:2]
        config = self.config.encoding
        objects = [
            RegionObject(mask=m.mask, dynamic=not signals.is_static(m.instance_id))
            for m in captured.shown
        ]
        tiles = partition_tiles(
            shape, objects, tile_size=config.tile_size, margin_px=config.margin_px,
            new_content_xy=signals.new_content_xy, min_new_points=config.min_new_points,
        )  # fmt: skip
        layout = RegionLayout(tile_size=config.tile_size, tiles=tiles)
        priors = [
            prior_for(m.instance_id, m.class_id, m.mask, config.prior_epsilon_px)
            for m in captured.shown[:MAX_INSTANCES]
        ]
        boxes = new_content_boxes(tiles, config.tile_size, shape)[:MAX_INSTANCES]
        return Offload(
            image=self.encoder.encode(frame.image, layout),
            priors=tuple(p for p in priors if p is not None),
            new_content_boxes=tuple(boxes),
        )

    async def _offload(
        self, captured: Captured, server_id: str, stub: EdgeStub, directory: ServerDirectory
    ) -> None:
        loop = asyncio.get_running_loop()
        frame = captured.frame
        log.debug("%s: sending frame %d (%s)", self.config.client_id, frame.index,
                  getattr(self.policy, "reason", self.policy.name))  # fmt: skip
        self.policy.sent()
        self.recorder.offloads_sent += 1
        try:
            timeout_s = None
            epoch = directory.epoch(server_id)
            if self._greeted.get(server_id) != epoch:  # new, or restarted since its Hello
                await stub.hello(server_id, self._hello())
                self._greeted[server_id] = epoch
                timeout_s = max(self.config.warmup_timeout_s, self.config.request_timeout_s)
            offload = await loop.run_in_executor(self._executor, self.prepare_offload, captured)
            request = InferRequest(
                client_id=self.config.client_id,
                frame_id=frame.index,
                capture_time_s=time.time() - (loop.time() - self.capture_time(frame.index)),
                image=offload.image,
                priors=offload.priors,
                new_content_boxes=offload.new_content_boxes,
                source_ref=self.source.ref,
            )
            sent_at = loop.time()
            exchange = await stub.infer(server_id, request, timeout_s=timeout_s)
            rtt_ms = (loop.time() - sent_at) * 1e3
            await loop.run_in_executor(self._executor, self.accept_reply, captured, exchange.reply)
            self.recorder.server_id = server_id
            self.recorder.answered(rtt_ms, exchange.bytes_up, exchange.bytes_down)
        except CodecError as error:
            log.warning("%s: frame %d not encoded: %s", self.config.client_id, frame.index, error)
            self.recorder.failed(type(error).__name__)
        except EdgeError as error:
            log.info("%s: frame %d: %s", self.config.client_id, frame.index, error)
            self.recorder.failed(error.status.name)
        except TransportError as error:
            log.info("%s: frame %d: %s", self.config.client_id, frame.index, error)
            self._greeted.pop(server_id, None)
            self.recorder.failed(type(error).__name__)
        except ProtocolError as error:  # a request this device built is not valid on the wire
            log.error("%s: frame %d not sent: %s", self.config.client_id, frame.index, error)
            self.recorder.failed(type(error).__name__)
        finally:
            self.policy.finished()

    async def _segment_on_device(self, captured: Captured) -> None:
        """Mobile-only: the model runs on the device's accelerator (its own thread, so the
        device thread keeps tracking at camera rate), then its masks go to the tracker on the
        device thread. Counted as an offload answered with no bytes, whose "round trip" is the
        model time."""
        assert self.on_device is not None and self._model_executor is not None
        loop = asyncio.get_running_loop()
        self.policy.sent()
        self.recorder.offloads_sent += 1
        try:
            result = await loop.run_in_executor(
                self._model_executor, self.on_device.segment, captured.frame
            )
            await loop.run_in_executor(self._executor, self.accept_masks, captured, result.found)
            self.recorder.answered(result.model_ms, 0, 0)
        finally:
            self.policy.finished()

    def accept_reply(self, captured: Captured, reply: InferReply) -> None:
        """Device thread: rasterise the reply's contours, give each instance its stable id
        (matched to what was shown on the frame sent) and hand them to the tracker."""
        height, width = captured.frame.image.shape[:2]
        found = [
            (instance.class_id, instance.score, rings_to_mask(instance.rings, height, width))
            for instance in reply.instances
        ]
        self.accept_masks(captured, found)

    def accept_masks(
        self,
        captured: Captured,
        found: list[tuple[int, float, np.ndarray]],
    ) -> None:
        """Stable ids for ``found`` (class id, score, (H, W) bool mask: a model's result, at the
        edge or on the device, hence method "edge") of the frame captured, then the tracker's
        update and the newest-result bookkeeping."""
        frame = captured.frame
        ids = self._identity.assign(
            [mask for _, _, mask in found],
            [class_id for class_id, _, _ in found],
            [(m.instance_id, m.class_id, m.mask) for m in captured.shown],
        )
        masks = [
            TrackedMask(
                instance_id=instance_id,
                class_id=class_id,
                score=score,
                mask=mask,
                source_frame=frame.index,
                method="edge",
            )
            for instance_id, (class_id, score, mask) in zip(ids, found, strict=True)
        ]
        self.tracker.update(frame.index, frame.image, masks)
        if self._trace is not None:
            self._trace.result(frame.index, after_frame=self._last_index, instances=len(masks))
        if frame.index >= self._edge_frame:  # an older reply than the one held changes nothing
            self._edge_frame = frame.index
            self._edge_masks = {m.instance_id: m.mask for m in masks}

    def _hello(self) -> Hello:
        k = self.source.intrinsics
        return Hello(
            client_id=self.config.client_id,
            fx=k.fx,
            fy=k.fy,
            cx=k.cx,
            cy=k.cy,
            width=k.width,
            height=k.height,
            fps=self.fps,
            capabilities=(self.tracker.name,),
        )
