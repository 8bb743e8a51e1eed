"""The edge segmentation service on zenoh: Hello and Infer requests, liveliness, Stats.

Key expressions (see edgeis.protocol.keys): the server serves
``edgeis/v1/srv/<server_id>/edgeis.Segmentation/*`` (methods ``Hello`` and ``Infer``), holds the
liveliness token ``edgeis/v1/alive/<server_id>`` while it accepts requests, and publishes
``Stats`` on ``edgeis/v1/stats/<server_id>`` every ``stats_period_s``.

Admission, before a request reaches the queue: zenoh drops messages over
``max_request_bytes`` (plus envelope room) before they are copied out; queries beyond
``max_pending_queries`` unanswered ones (or ``max_pending_bytes`` of payload) are refused at
once; each client id is rate limited (``ratelimit``); an image must fit the size limits and its
own header must announce the size it declares (``imageguard``). With ``metrics_port`` set,
Prometheus metrics are served (``metrics``).
"""

from __future__ import annotations

import asyncio
import logging
import statistics
import time
from collections import Counter, deque
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

from edgeis.codecs import decodable_codecs
from edgeis.protocol import (
    SERVICE_SEGMENTATION,
    Hello,
    HelloReply,
    InferReply,
    InferRequest,
    ProtocolError,
    ServerTimings,
    Stats,
    StatusCode,
    decode_request,
    decode_request_body,
    encode_reply,
    encode_stats,
    parse_query_key,
    server_liveliness_key,
    server_queryable_key,
    server_stats_key,
)
from edgeis.server.batcher import Batcher, DeadlineExceeded, QueueFull
from edgeis.server.config import ServerConfig
from edgeis.server.imageguard import ImageHeaderError, check_image_header
from edgeis.server.inference import BatchInference, InferenceResult, RequestFailed
from edgeis.server.metrics import MetricsEndpoint, ServerMetrics
from edgeis.server.ratelimit import RateLimiter
from edgeis.server.segmenters import Segmenter, SegmenterError
from edgeis.server.worker import WorkerBatch
from edgeis.transport import AsyncZenoh, IncomingQuery

log = logging.getLogger(__name__)

CLIENT_ACTIVE_S = 30.0  # a client counts as connected this long after its last request
MAX_TRACKED_CLIENTS = 4096  # client ids remembered for the Stats' client count
_MODEL_MS_WINDOW = 256
ENVELOPE_ROOM_BYTES = 64 * 1024  # zenoh's message limit is max_request_bytes + this
_METHODS = ("Hello", "Infer")


class SegmentationServer:
    """Serves one segmenter on zenoh. Use ``async with`` (or ``start``/``close``)."""

    def __init__(self, config: ServerConfig, segmenter: Segmenter) -> None:
        self.config = config
        self.segmenter = segmenter
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="segmenter")
        self.metrics = ServerMetrics(
            queue_depth=lambda: self.batcher.queue_depth,
            queue_capacity=lambda: self.batcher.queue_capacity,
            in_flight=lambda: self.batcher.in_flight,
            clients=self._active_clients,
        )
        self.batcher: Batcher[InferRequest, InferenceResult] = Batcher(
            WorkerBatch(
                BatchInference(segmenter, contour_epsilon_px=config.contour_epsilon_px),
                self.metrics,
            ),
            executor=self._executor,
            max_batch=config.max_batch,
            max_wait_ms=config.max_wait_ms,
            queue_capacity=config.queue_capacity,
        )
        self.replies_by_status: Counter[StatusCode] = Counter()
        self._model_ms: deque[float] = deque(maxlen=_MODEL_MS_WINDOW)
        self._clients: dict[str, float] = {}
        self._zenoh: AsyncZenoh | None = None
        self._tasks: list[asyncio.Task[None]] = []
        self._answering: set[asyncio.Task[None]] = set()
        self._unanswered: dict[IncomingQuery, float] = {}  # query -> arrival, time.monotonic()
        self._pending_bytes = 0  # payload bytes of the unanswered queries
        self._closing = False
        self.rate_limiter = (
            None
            if config.rate_limit_per_s is None
            else RateLimiter(rate_per_s=config.rate_limit_per_s, burst=config.rate_limit_burst)
        )
        self.metrics_endpoint: MetricsEndpoint | None = None
        self._withdraw_liveliness: Callable[[], None] | None = None

    async def __aenter__(self) -> SegmentationServer:
        await self.start()
        return self

    async def __aexit__(self, *exc_info: object) -> None:
        await self.close()

    async def start(self) -> None:
        """Open zenoh, start the batcher, serve, announce liveliness and publish stats."""
        settings = self.config.zenoh
        if settings.max_message_bytes is None:
            limit = self.config.max_request_bytes + ENVELOPE_ROOM_BYTES
            settings = replace(settings, max_message_bytes=limit)
        self._zenoh = await AsyncZenoh.open(settings)
        if self.config.metrics_port is not None:
            self.metrics_endpoint = MetricsEndpoint(
                self.metrics.registry.render,
                host=self.config.metrics_host,
                port=self.config.metrics_port,
            )
            try:
                await self.metrics_endpoint.start()
            except OSError:  # e.g. the port is taken: leave no zenoh session open behind
                await self._zenoh.close()
                self._zenoh = None
                raise
        self._tasks = [
            asyncio.create_task(self.batcher.run(), name="batcher"),
            asyncio.create_task(self._publish_stats(), name="stats"),
        ]
        for task in self._tasks:
            task.add_done_callback(self._on_background_done)
        server_id = self.config.server_id
        self._zenoh.serve(server_queryable_key(server_id, SERVICE_SEGMENTATION), self._on_query)
        self._withdraw_liveliness = self._zenoh.declare_liveliness(server_liveliness_key(server_id))
        log.info(
            "server %s serving %s (max_batch=%d, queue=%d) on %s",
            server_id,
            self.segmenter.name,
            self.config.max_batch,
            self.config.queue_capacity,
            ",".join(self.config.zenoh.listen or ()) or "(no listen endpoint set here)",
        )

    def _on_background_done(self, task: asyncio.Task[None]) -> None:
        """A batcher or stats task that ended on its own: the server cannot serve any more, so
        it says why, withdraws liveliness (devices move to another server) and answers
        UNAVAILABLE from then on, instead of leaving requests unanswered."""
        if task.cancelled() or self._closing:
            return
        error = task.exception()
        log.critical("server %s: its %s task ended (%r); no longer serving",
                     self.config.server_id, task.get_name(), error, exc_info=error)  # fmt: skip
        self._closing = True
        if self._withdraw_liveliness is not None:
            self._withdraw_liveliness()
            self._withdraw_liveliness = None

    async def close(self) -> None:
        """Withdraw liveliness, answer every pending request with UNAVAILABLE, close zenoh."""
        self._closing = True
        if self._withdraw_liveliness is not None:  # devices stop choosing this server first
            self._withdraw_liveliness()
            self._withdraw_liveliness = None
        for task in [*self._tasks, *self._answering]:
            task.cancel()
        await asyncio.gather(*self._tasks, *self._answering, return_exceptions=True)
        self._tasks.clear()
        for query in list(self._unanswered):  # queries whose task was cancelled before it ran
            self._reply(query, 0, StatusCode.UNAVAILABLE, "server is shutting down")
        if self.metrics_endpoint is not None:
            await self.metrics_endpoint.close()
            self.metrics_endpoint = None
        if self._zenoh is not None:
            await self._zenoh.close()
            self._zenoh = None
        self._executor.shutdown(wait=True, cancel_futures=True)
        log.info("server %s closed", self.config.server_id)

    def stats(self) -> Stats:
        """What this server publishes about its load."""
        counters = self.batcher.counters
        errors = sum(n for status, n in self.replies_by_status.items() if status != StatusCode.OK)
        return Stats(
            server_id=self.config.server_id,
            time_s=time.time(),
            queue_depth=self.batcher.queue_depth,
            queue_capacity=self.batcher.queue_capacity,
            in_flight=self.batcher.in_flight,
            requests_total=sum(self.replies_by_status.values()),
            errors_total=errors,
            batches_total=counters.batches,
            mean_batch_size=counters.mean_batch_size,
            model_ms_p50=statistics.median(self._model_ms) if self._model_ms else 0.0,
            clients=self._active_clients(),
        )

    def _active_clients(self) -> int:
        now = time.monotonic()
        return sum(1 for seen in self._clients.values() if now - seen < CLIENT_ACTIVE_S)

    # --- requests --------------------------------------------------------------------------

    def _on_query(self, query: IncomingQuery) -> None:
        self._unanswered[query] = time.monotonic()
        self._pending_bytes += len(query.payload)
        if self._closing:
            detail = "server is shutting down"
            self._reply(query, self._request_id(query), StatusCode.UNAVAILABLE, detail)
            return
        if (
            len(self._unanswered) > self.config.max_pending_queries
            or self._pending_bytes > self.config.max_pending_bytes
        ):
            self._refuse_overloaded(query)
            return
        task = asyncio.create_task(self._answer(query))
        self._answering.add(task)
        task.add_done_callback(self._answering.discard)

    def _refuse_overloaded(self, query: IncomingQuery) -> None:
        """Answer RESOURCE_EXHAUSTED now, without queueing (the envelope read for its id)."""
        self.metrics.overloaded.inc()
        rid = self._request_id(query)
        detail = (
            f"server overloaded: {len(self._unanswered) - 1} queries "
            f"({self._pending_bytes - len(query.payload)} bytes) pending"
        )
        self._reply(query, rid, StatusCode.RESOURCE_EXHAUSTED, detail)

    def _request_id(self, query: IncomingQuery) -> int:
        """The id a refusal answers to (the envelope read for it; 0 when it cannot be read)."""
        try:
            return decode_request(query.payload, max_bytes=self.config.max_request_bytes).request_id
        except ProtocolError as error:
            return error.request_id or 0

    async def _answer(self, query: IncomingQuery) -> None:
        request_id = 0
        try:
            _, _, key_method = parse_query_key(query.key)
            envelope = decode_request(query.payload, max_bytes=self.config.max_request_bytes)
            request_id = envelope.request_id
            if envelope.method != key_method:
                raise RequestFailed(
                    StatusCode.INVALID_ARGUMENT,
                    f"envelope method {envelope.method!r} differs from key method {key_method!r}",
                )
            message = decode_request_body(envelope)
            self._admit(message.client_id)
            if isinstance(message, Hello):
                reply = self._hello(message)
            else:
                # The client's deadline runs from the request's arrival (protocol.envelope).
                arrived = self._unanswered.get(query, time.monotonic())
                deadline = arrived + envelope.timeout_ms / 1e3
                reply = await self._infer(message, deadline)
            self._reply(query, request_id, StatusCode.OK, "", reply)
        except ProtocolError as error:
            rid = error.request_id if error.request_id is not None else request_id
            self._reply(query, rid, error.status, error.message)
        except RequestFailed as error:
            self._reply(query, request_id, error.status, error.detail)
        except QueueFull as error:
            self._reply(query, request_id, StatusCode.RESOURCE_EXHAUSTED, str(error))
        except DeadlineExceeded as error:
            self._reply(query, request_id, StatusCode.DEADLINE_EXCEEDED, str(error))
        except asyncio.CancelledError:
            self._reply(query, request_id, StatusCode.UNAVAILABLE, "server is shutting down")
            raise
        except Exception:  # last-resort boundary: one request's bug must not stop the server
            log.exception("request %d on %s failed", request_id, query.key)
            self._reply(query, request_id, StatusCode.INTERNAL, "internal server error")

    def _admit(self, client_id: str) -> None:
        """RequestFailed(RESOURCE_EXHAUSTED) if ``client_id`` is over its rate limit."""
        limiter = self.rate_limiter
        if limiter is None or limiter.allow(client_id):
            return
        self.metrics.rate_limited.inc()
        raise RequestFailed(
            StatusCode.RESOURCE_EXHAUSTED,
            f"client {client_id!r} is over its rate limit of {limiter.rate_per_s:g} requests/s "
            f"(burst {limiter.burst:g}); retry in {limiter.retry_after_s(client_id):.2f} s",
        )

    def _hello(self, hello: Hello) -> HelloReply:
        self._clients[hello.client_id] = time.monotonic()
        self._prune_clients()
        log.info(
            "hello from %s (%dx%d @ %.0f fps)",
            hello.client_id,
            hello.width,
            hello.height,
            hello.fps,
            extra={"fields": {"event": "hello", "client": hello.client_id}},
        )
        return HelloReply(
            server_id=self.config.server_id,
            model_name=self.segmenter.name,
            class_names=self.segmenter.class_names,
            max_request_bytes=self.config.max_request_bytes,
            max_batch=self.config.max_batch,
            max_image_width=self.config.max_image_width,
            max_image_height=self.config.max_image_height,
            codecs=decodable_codecs(),
        )

    async def _infer(self, request: InferRequest, deadline: float) -> InferReply:
        """Answer ``request`` by ``deadline`` (``time.monotonic()`` seconds)."""
        self._clients[request.client_id] = time.monotonic()
        self._prune_clients()
        image = request.image
        if image.width > self.config.max_image_width or image.height > self.config.max_image_height:
            raise RequestFailed(
                StatusCode.INVALID_ARGUMENT,
                f"image is {image.width}x{image.height}, the limit is "
                f"{self.config.max_image_width}x{self.config.max_image_height}",
            )
        try:
            check_image_header(image)
        except ImageHeaderError as error:
            raise RequestFailed(StatusCode.INVALID_ARGUMENT, f"image: {error}") from None
        allowed, ref = self.config.allowed_source_refs, request.source_ref
        # A prefix is a path for folder and file sources: ".." would climb out of it.
        if allowed is not None and ref and (not ref.startswith(allowed) or ".." in ref):
            raise RequestFailed(
                StatusCode.INVALID_ARGUMENT,
                f"source_ref {ref[:80]!r} is not served here",
            )
        prepare = getattr(self.segmenter, "prepare", None)  # optional hook, see Segmenter
        if prepare is not None and ref:
            try:
                await asyncio.wait_for(
                    asyncio.to_thread(prepare, ref), max(0.0, deadline - time.monotonic())
                )
            except SegmenterError as error:
                raise RequestFailed(StatusCode.INVALID_ARGUMENT, str(error)) from None
            except TimeoutError:
                raise RequestFailed(
                    StatusCode.DEADLINE_EXCEEDED, f"preparing {ref[:80]!r} outlasted the deadline"
                ) from None
        remaining_s = deadline - time.monotonic()
        result, info = await self.batcher.submit(request, timeout_s=remaining_s)
        self.metrics.queued.observe(info.queued_ms / 1e3)
        self._model_ms.append(result.model_ms)
        return InferReply(
            frame_id=request.frame_id,
            server_id=self.config.server_id,
            instances=result.instances,
            timings=ServerTimings(
                queued_ms=info.queued_ms,
                decode_ms=result.decode_ms,
                model_ms=result.model_ms,
                encode_ms=result.encode_ms,
                batch_size=info.batch_size,
            ),
        )

    def _prune_clients(self) -> None:
        """Past MAX_TRACKED_CLIENTS, forget idle clients, then the least recent, down to 3/4."""
        if len(self._clients) > MAX_TRACKED_CLIENTS:
            now = time.monotonic()
            recent = sorted(self._clients.items(), key=lambda item: item[1])
            recent = [(c, t) for c, t in recent if now - t < CLIENT_ACTIVE_S]
            self._clients = dict(recent[-(MAX_TRACKED_CLIENTS * 3 // 4) :])

    def _reply(
        self,
        query: IncomingQuery,
        request_id: int,
        status: StatusCode,
        detail: str,
        message: HelloReply | InferReply | None = None,
    ) -> None:
        try:
            payload = encode_reply(
                request_id=request_id, status=status, detail=detail, message=message
            )
        except ProtocolError as error:
            log.error("reply to request %d could not be encoded: %s", request_id, error)
            status = StatusCode.INTERNAL
            payload = encode_reply(
                request_id=request_id, status=status, detail=f"reply not encodable: {error}"
            )
        self.replies_by_status[status] += 1
        arrived = self._unanswered.pop(query, None)
        if arrived is not None:
            self._pending_bytes -= len(query.payload)
        method = query.key.rsplit("/", 1)[-1]
        method = method if method in _METHODS else "other"
        self.metrics.requests.inc(method=method, status=status.name)
        if arrived is not None:
            elapsed_s = time.monotonic() - arrived
            self.metrics.latency.observe(elapsed_s, method=method)
        if status not in (StatusCode.OK, StatusCode.INTERNAL):
            log.debug(
                "request %d on %s: %s %s",
                request_id,
                query.key,
                status.name,
                detail,
                extra={"fields": {"event": "refused", "status": status.name, "id": request_id}},
            )
        query.reply(payload)

    async def _publish_stats(self) -> None:
        assert self._zenoh is not None
        key = server_stats_key(self.config.server_id)
        while True:
            await asyncio.sleep(self.config.stats_period_s)
            try:
                self._zenoh.publish(key, encode_stats(self.stats()))
            except Exception:  # one lost sample must not end the stats (discovery reads them)
                log.exception("server %s: stats not published", self.config.server_id)
