"""The live device: a paced capture loop around the device core, offloading over zenoh.

``DeviceClient`` drives one ``DevicePipeline`` (``edgeis.client.pipeline``: tracker, offload
policy, region encoder, measurements) on the wall clock. Tasks of a device (one asyncio
TaskGroup): the capture loop, which takes the camera's newest frame at the source rate by the
clock (frames the device was too busy for are skipped, as a real camera would drop them) and
has the pipeline process it; and one task per request in flight, which greets the server when
needed, has the pipeline encode the frame, sends it and hands the edge's reply back. Pipeline
steps run in the device's own worker thread, in order, so the event loop only moves bytes.
Scoring, the trace and the overlay are the pipeline's observers (``edgeis.client.observers``).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
import math
import time
from concurrent.futures import ThreadPoolExecutor

from edgeis.client.config import ClientConfig
from edgeis.client.discovery import ServerDirectory
from edgeis.client.edge import EdgeError, EdgeStub
from edgeis.client.interfaces import MaskTracker
from edgeis.client.observers import OverlayObserver, Scoring, TraceObserver
from edgeis.client.overlay import OverlayWriter
from edgeis.client.pipeline import DevicePipeline, FrameStep, MeasuredCost, device_hello
from edgeis.client.recording import RequestRecorder
from edgeis.client.report import ClientReport
from edgeis.client.status import link_text
from edgeis.client.trace import FrameTrace
from edgeis.datasets import FrameSource, open_source
from edgeis.datasets.preload import PreloadedSource
from edgeis.encoding.errors import CodecError
from edgeis.netem import NetworkProfile, ShapingProxy, resolve_profile
from edgeis.protocol import Hello, ProtocolError
from edgeis.transport import AsyncZenoh, Connector, TransportError, ZenohSettings
from edgeis.transport.settings import tcp_host_port

log = logging.getLogger(__name__)


class DeviceClient:
    """Runs one device against the edge for a while and reports what it measured (run once).

    The pipeline's steps run on the device thread; its recorder is also written from the
    event loop (request outcomes), each update a single append or increment.
    """

    def __init__(
        self,
        config: ClientConfig,
        *,
        source: FrameSource | None = None,
        connector: Connector = AsyncZenoh.open,
        tracker: MaskTracker | None = None,
    ) -> None:
        """``source`` defaults to opening ``config.source``; ``connector`` opens the session from
        ``config.zenoh`` (default: a zenoh session; a ``MemoryNetwork``'s ``open`` joins
        in-process peers); ``tracker`` defaults to building ``config.tracker``."""
        self.config = config
        self._connector = connector
        self.network: NetworkProfile | None = (
            None if config.network == "none" else resolve_profile(config.network)
        )
        if self.network is not None and connector != AsyncZenoh.open:
            raise ValueError("an emulated network shapes a zenoh link: it needs a zenoh session")
        self.source: FrameSource = source if source is not None else open_source(config.source)
        self.fps = config.fps or self.source.fps
        self.pipeline = DevicePipeline.from_config(
            config, fps=self.fps, source_ref=self.source.ref, intrinsics=self.source.intrinsics,
            cost=MeasuredCost(time.perf_counter), tracker=tracker,
        )  # fmt: skip
        self.recorder = self.pipeline.recorder
        self.policy = self.pipeline.policy
        self._scoring = Scoring(self.recorder)
        self.pipeline.observers.append(self._scoring)
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix=config.client_id)
        self._model_executor = (
            None
            if self.pipeline.on_device is None
            else ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"{config.client_id}-model")
        )
        self._greeted: dict[str, int] = {}  # server id -> directory epoch of its Hello
        self._model_input: dict[str, tuple[int, int]] = {}  # server id -> its HelloReply's sides
        self._t0 = 0.0

    async def run(self, seconds: float) -> ClientReport:
        """Capture for ``seconds`` (at most to the end of the source) and report."""
        async with contextlib.AsyncExitStack() as stack:
            if self.config.trace is not None:  # first: a path that cannot be written fails fast
                trace = FrameTrace(self.config.trace)
                stack.callback(trace.close)  # after the device thread's shutdown below
                self.pipeline.observers.append(TraceObserver(trace, self._scoring))
            directory: ServerDirectory | None = None
            stub: EdgeStub | None = None
            if self.pipeline.on_device is None:
                directory, stub = await self._connect(stack)
            else:  # mobile-only: no zenoh session, the model on the device
                self.recorder.server_id = "on-device"
            if self.config.record is not None:
                recorder = RequestRecorder(self.config.record, hello=self._hello())
                stack.callback(recorder.close)
                self.pipeline.observers.append(recorder)
            writer = OverlayWriter(
                video_path=self.config.video_out, png_dir=self.config.png_dir, fps=self.fps,
                class_names=self.source.class_names, link=link_text(self.config),
            )  # fmt: skip
            stack.callback(writer.close)
            self.pipeline.observers.append(OverlayObserver(writer))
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
                await self._capture_loop(duration, group, directory, stub)
            return self.recorder.report(duration)

    async def _connect(self, stack: contextlib.AsyncExitStack) -> tuple[ServerDirectory, EdgeStub]:
        """The transport session (closed by ``stack``), the server directory and the edge stub;
        waits for a server unless one is fixed by configuration."""
        settings = await self._through_network(stack, self.config.zenoh)
        transport = await self._connector(settings)
        stack.push_async_callback(transport.close)
        directory = ServerDirectory(transport)
        stub = EdgeStub(transport, timeout_s=self.config.request_timeout_s)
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
            self.pipeline.dropped(newest - next_index)
            step = await loop.run_in_executor(self._executor, self._process, newest)
            next_index = newest + 1
            if not step.send:
                continue
            if directory is None or stub is None:
                task = group.create_task(self._segment_on_device(step))
            else:
                server_id = self.config.server_id or directory.choose()
                if server_id is None:
                    self.recorder.no_server += 1
                    continue
                task = group.create_task(self._offload(step, server_id, stub, directory))
            offloads.add(task)
            task.add_done_callback(offloads.discard)
        for task in offloads:  # the run is over: requests still out are abandoned
            task.cancel()

    def _process(self, index: int) -> FrameStep:
        """Device thread: grab camera frame ``index`` and have the pipeline process it."""
        return self.pipeline.process(self.source.frame(index))

    def capture_time(self, index: int) -> float:
        """Event-loop time at which camera frame ``index`` was captured."""
        return self._t0 + index / self.fps

    async def _offload(
        self, step: FrameStep, server_id: str, stub: EdgeStub, directory: ServerDirectory
    ) -> None:
        loop = asyncio.get_running_loop()
        frame = step.frame
        log.debug("%s: sending frame %d (%s)", self.config.client_id, frame.index,
                  getattr(self.policy, "reason", self.policy.name))  # fmt: skip
        self.pipeline.begin_offload()
        try:
            timeout_s = None
            epoch = directory.epoch(server_id)
            if self._greeted.get(server_id) != epoch:  # new, or restarted since its Hello
                greeted_at = loop.time()
                greeting = await stub.hello(server_id, self._hello())
                self.pipeline.greeted(rtt_ms=(loop.time() - greeted_at) * 1e3)
                self._greeted[server_id] = epoch
                self._model_input[server_id] = (greeting.input_min_side, greeting.input_max_side)
                timeout_s = max(self.config.warmup_timeout_s, self.config.request_timeout_s)
            capture_time_s = time.time() - (loop.time() - self.capture_time(frame.index))
            built = await loop.run_in_executor(
                self._executor,
                lambda: self.pipeline.encode(
                    step,
                    capture_time_s=capture_time_s,
                    now_s=loop.time() - self._t0,
                    model_input=self._model_input[server_id],
                ),
            )
            sent_at = loop.time()
            exchange = await stub.infer(server_id, built.request, timeout_s=timeout_s)
            rtt_ms = (loop.time() - sent_at) * 1e3
            await loop.run_in_executor(
                self._executor, self.pipeline.accept_reply, step, exchange.reply, built.request
            )
            self.recorder.server_id = server_id
            self.pipeline.answered(
                rtt_ms=rtt_ms, bytes_up=exchange.bytes_up, bytes_down=exchange.bytes_down
            )
        except CodecError as error:
            log.warning("%s: frame %d not encoded: %s", self.config.client_id, frame.index, error)
            self.pipeline.failed(type(error).__name__)
        except EdgeError as error:
            log.info("%s: frame %d: %s", self.config.client_id, frame.index, error)
            if error.detail.startswith("client_id:"):  # e.g. the server forgot this device's
                self._greeted.pop(server_id, None)  # Hello: greet it again next time
            self.pipeline.failed(error.status.name)
        except TransportError as error:
            log.info("%s: frame %d: %s", self.config.client_id, frame.index, error)
            self._greeted.pop(server_id, None)
            self.pipeline.failed(type(error).__name__)
        except ProtocolError as error:  # a request this device built is not valid on the wire
            log.error("%s: frame %d not sent: %s", self.config.client_id, frame.index, error)
            self.pipeline.failed(type(error).__name__)
        finally:
            self.pipeline.end_offload()

    async def _segment_on_device(self, step: FrameStep) -> None:
        """Mobile-only: the model runs on the device's accelerator (its own thread, so the
        device thread keeps tracking at camera rate), then its masks go to the tracker on the
        device thread. Counted as an offload answered with no bytes, whose "round trip" is the
        model time."""
        on_device = self.pipeline.on_device
        assert on_device is not None and self._model_executor is not None
        loop = asyncio.get_running_loop()
        self.pipeline.begin_offload()
        try:
            result = await loop.run_in_executor(self._model_executor, on_device.segment, step.frame)
            await loop.run_in_executor(
                self._executor, self.pipeline.accept_masks, step, result.found
            )
            self.pipeline.answered(rtt_ms=result.model_ms, bytes_up=0, bytes_down=0)
        finally:
            self.pipeline.end_offload()

    def _hello(self) -> Hello:
        return device_hello(
            self.config.client_id, self.source.intrinsics, fps=self.fps,
            tracker=self.pipeline.tracker.name,
        )  # fmt: skip
