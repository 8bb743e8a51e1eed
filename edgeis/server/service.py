"""The edge segmentation service on zenoh: Hello and Infer requests, liveliness, Stats.

Key expressions (see edgeis.protocol.keys): the server serves
``edgeis/v2/srv/<server_id>/<client_id>/edgeis.Segmentation/*`` (methods ``Hello`` and ``Infer``)
and, deprecated, the v1 layout without the client id; holds the liveliness token
``edgeis/v1/alive/<server_id>`` while it accepts requests, and publishes ``Stats`` on
``edgeis/v1/stats/<server_id>`` every ``stats_period_s``.

Admission, before a request reaches the queue: zenoh drops messages over
``max_request_bytes`` (plus envelope room) before they are copied out; in zenoh's own callback
(``QueryBounds``), a payload over ``max_request_bytes`` (whatever path it came by, shared memory
included) and queries beyond ``max_pending_queries`` unanswered ones, ``max_pending_bytes`` of
payload or ``max_pending_per_client`` of one identity are answered at once; then each identity
is rate limited, must have said Hello before Infer, and has a decode budget (``admission``); an
image must fit the size limits, its own header must announce the size it declares and its
decode cost must be bounded (``imageguard``); it is decoded in a bounded pool with a deadline
(``decodepool``), so the model worker only runs the model. With ``metrics_port`` set,
Prometheus metrics are served (``metrics``).

Reply details name the offending field and a fixed reason (``admission.Reason``), or repeat the
request's own values; none holds a path of the server's filesystem or a library's message.

Shared memory is off for the server's zenoh session unless ``[zenoh] shared_memory = true``
(``edgeis.transport.settings``), and the server warns at start when it listens beyond loopback
without TLS or without an access control list.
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

from edgeis.encoding.decoders import decodable_codecs
from edgeis.protocol import (
    SERVICE_SEGMENTATION,
    Hello,
    HelloReply,
    InferReply,
    InferRequest,
    ProtocolError,
    Stats,
    StatusCode,
    client_queryable_key,
    decode_request,
    decode_request_body,
    encode_reply,
    encode_stats,
    parse_request_key,
    peek_request_id,
    server_liveliness_key,
    server_queryable_key,
    server_stats_key,
)
from edgeis.server.admission import Admission, Reason, refusal
from edgeis.server.batcher import Batcher, DeadlineExceeded, QueueFull
from edgeis.server.config import ServerConfig
from edgeis.server.hardware import CONFIGURED
from edgeis.server.inference import (
    BatchInference,
    DecodedRequest,
    InferenceResult,
    RequestFailed,
    infer_reply,
)
from edgeis.server.intake import FrameIntake
from edgeis.server.metrics import MetricsEndpoint, ServerMetrics
from edgeis.server.search import FullSearchPolicy
from edgeis.server.segmenters import Segmenter
from edgeis.server.worker import WorkerBatch
from edgeis.transport import AsyncZenoh, Connector, IncomingQuery, QueryBounds, Refusal, Transport
from edgeis.transport.settings import exposure_warning

log = logging.getLogger(__name__)

CLIENT_ACTIVE_S = 30.0  # a client counts as connected this long after its last request
MAX_TRACKED_CLIENTS = 4096  # client ids remembered for the Stats' client count
_MODEL_MS_WINDOW = 256
ENVELOPE_ROOM_BYTES = 64 * 1024  # zenoh's message limit is max_request_bytes + this
_METHODS = ("Hello", "Infer")


class SegmentationServer:
    """Serves one segmenter on zenoh. Use ``async with`` (or ``start``/``close``).

    ``connector`` opens the server's session from its settings (default: a zenoh session; a
    ``MemoryNetwork``'s ``open`` serves in-process peers).
    """

    def __init__(
        self,
        config: ServerConfig,
        segmenter: Segmenter,
        *,
        connector: Connector = AsyncZenoh.open,
        batch_source: str = CONFIGURED,
    ) -> None:
        self.config = config
        self._connector = connector
        self.segmenter = segmenter
        self.batch_source = batch_source  # how config.max_batch was set (edgeis.server.hardware)
        self.accelerated = config.segmenter.accelerate and segmenter.name == "maskrcnn"
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="segmenter")
        self.metrics = ServerMetrics(
            queue_depth=lambda: self.batcher.queue_depth,
            queue_capacity=lambda: self.batcher.queue_capacity,
            in_flight=lambda: self.batcher.in_flight,
            clients=self._active_clients,
        )
        self.batcher: Batcher[DecodedRequest, InferenceResult] = Batcher(
            WorkerBatch(
                BatchInference(
                    segmenter,
                    contour_epsilon_px=config.contour_epsilon_px,
                    full_search=FullSearchPolicy(config.full_search) if self.accelerated else None,
                ),
                self.metrics,
            ),
            executor=self._executor,
            max_batch=config.max_batch,
            max_wait_ms=config.max_wait_ms,
            queue_capacity=config.queue_capacity,
            order=config.scheduling,
        )
        self.replies_by_status: Counter[StatusCode] = Counter()
        self._model_ms: deque[float] = deque(maxlen=_MODEL_MS_WINDOW)
        self._clients: dict[str, float] = {}
        self._transport: Transport | None = None
        self._tasks: list[asyncio.Task[None]] = []
        self._answering: set[asyncio.Task[None]] = set()
        self._unanswered: dict[IncomingQuery, float] = {}  # query -> arrival, time.monotonic()
        self._closing = False
        self.admission = Admission(config)
        self.intake = FrameIntake(config, segmenter, self.admission, self.metrics)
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
        if settings.shared_memory is None:  # see edgeis.transport.settings: off unless asked
            settings = replace(settings, shared_memory=False)
        warning = exposure_warning(settings)
        if warning is not None:
            log.warning("server %s is %s", self.config.server_id, warning)
        if hasattr(self.segmenter, "prepare") and not self.config.allowed_source_refs:
            log.warning(
                "server %s: %s opens the sources requests name, and none is allowed; list the "
                "prefixes it may open in allowed_source_refs (--allow-source synthetic:)",
                self.config.server_id, self.segmenter.name,
            )  # fmt: skip
        self._transport = await self._connector(settings)
        if self.config.metrics_port is not None:
            self.metrics_endpoint = MetricsEndpoint(
                self.metrics.registry.render,
                host=self.config.metrics_host,
                port=self.config.metrics_port,
            )
            try:
                await self.metrics_endpoint.start()
            except OSError:  # e.g. the port is taken: leave no zenoh session open behind
                await self._transport.close()
                self._transport = None
                raise
        self._tasks = [
            asyncio.create_task(self.batcher.run(), name="batcher"),
            asyncio.create_task(self._publish_stats(), name="stats"),
        ]
        for task in self._tasks:
            task.add_done_callback(self._on_background_done)
        server_id = self.config.server_id
        bounds = QueryBounds(
            max_queries=self.config.max_pending_queries,
            max_bytes=self.config.max_pending_bytes,
            max_payload_bytes=self.config.max_request_bytes,
            max_per_source=self.config.max_pending_per_client,
            source_of=_identity_of_key,
            refuse=self._refuse_in_transport,
        )
        for key in (
            client_queryable_key(server_id, SERVICE_SEGMENTATION),
            server_queryable_key(server_id, SERVICE_SEGMENTATION),
        ):
            self._transport.serve(key, self._on_query, bounds=bounds)
        alive = server_liveliness_key(server_id)
        self._withdraw_liveliness = self._transport.declare_liveliness(alive)
        log.info(
            "server %s serving %s%s (max_batch=%d %s, queue=%d) on %s",
            server_id,
            self.segmenter.name,
            ", accelerated" if self.accelerated else "",
            self.config.max_batch,
            self.batch_source,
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
        if self._transport is not None:
            await self._transport.close()
            self._transport = None
        self.intake.close()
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
            max_batch=self.config.max_batch,
            batch_source=self.batch_source,
            accelerated=self.accelerated,
        )

    def _active_clients(self) -> int:
        now = time.monotonic()
        return sum(1 for seen in self._clients.values() if now - seen < CLIENT_ACTIVE_S)

    # --- requests --------------------------------------------------------------------------

    def _on_query(self, query: IncomingQuery) -> None:
        """A query within the transport's bounds (see ``QueryBounds``), on the event loop."""
        self._unanswered[query] = time.monotonic()
        if self._closing:
            detail = "server is shutting down"
            self._reply(query, self._request_id(query), StatusCode.UNAVAILABLE, detail)
            return
        task = asyncio.create_task(self._answer(query))
        self._answering.add(task)
        task.add_done_callback(self._answering.discard)

    def _refuse_in_transport(self, why: Refusal, payload: bytes) -> bytes:
        """The reply to a query refused in zenoh's callback (runs on zenoh's thread)."""
        request_id = peek_request_id(payload) or 0
        if why is Refusal.TOO_LARGE:
            detail = refusal("request", Reason.TOO_LARGE)
        else:
            self.metrics.overloaded.inc()
            detail = f"server overloaded: {why.value}"
        self.metrics.requests.inc(method="other", status=StatusCode.RESOURCE_EXHAUSTED.name)
        return encode_reply(
            request_id=request_id, status=StatusCode.RESOURCE_EXHAUSTED, detail=detail
        )

    @property
    def pending(self) -> tuple[int, int]:
        """(queries, payload bytes) accepted and not yet answered."""
        return self._transport.waiting_queries if self._transport is not None else (0, 0)

    def _request_id(self, query: IncomingQuery) -> int:
        """The id a refusal answers to (the envelope read for it; 0 when it cannot be read)."""
        return peek_request_id(query.payload) or 0

    async def _answer(self, query: IncomingQuery) -> None:
        request_id = 0
        try:
            envelope = decode_request(query.payload, max_bytes=self.config.max_request_bytes)
            request_id = envelope.request_id
            key = parse_request_key(query.key)
            if envelope.method != key.method:
                raise RequestFailed(
                    StatusCode.INVALID_ARGUMENT,
                    f"envelope method {envelope.method!r} differs from key method {key.method!r}",
                )
            message = decode_request_body(envelope)
            identity = self.admission.identify(key, message.client_id)
            self._admit(identity)
            if isinstance(message, Hello):
                self.admission.hello(identity)
                reply = self._hello(message)
            else:
                self.admission.require_hello(identity)
                # The client's deadline runs from the request's arrival (protocol.envelope).
                arrived = self._unanswered.get(query, time.monotonic())
                deadline = arrived + envelope.timeout_ms / 1e3
                reply = await self._infer(message, identity, deadline)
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

    def _admit(self, identity: str) -> None:
        """RequestFailed(RESOURCE_EXHAUSTED) if ``identity`` is over its rate limit."""
        try:
            self.admission.admit(identity)
        except RequestFailed:
            self.metrics.rate_limited.inc()
            raise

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
            batch_source=self.batch_source,
            accelerated=self.accelerated,
            input_min_side=self.segmenter.input_sides[0],
            input_max_side=self.segmenter.input_sides[1],
        )

    async def _infer(self, request: InferRequest, identity: str, deadline: float) -> InferReply:
        """Answer ``request`` of ``identity`` by ``deadline`` (``time.monotonic()`` seconds)."""
        self._clients[request.client_id] = time.monotonic()
        self._prune_clients()
        with self.admission.working_for(identity):
            decoded = await self.intake.take(request, identity, deadline)
            remaining_s = deadline - time.monotonic()
            result, info = await self.batcher.submit(
                decoded, timeout_s=remaining_s, client=identity
            )
        self.metrics.queued.observe(info.queued_ms / 1e3)
        self._model_ms.append(result.model_ms)
        return infer_reply(
            request,
            result,
            server_id=self.config.server_id,
            queued_ms=info.queued_ms,
            batch_size=info.batch_size,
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
        assert self._transport is not None
        key = server_stats_key(self.config.server_id)
        while True:
            await asyncio.sleep(self.config.stats_period_s)
            try:
                self._transport.publish(key, encode_stats(self.stats()))
            except Exception:  # one lost sample must not end the stats (discovery reads them)
                log.exception("server %s: stats not published", self.config.server_id)


def _identity_of_key(key: str) -> str:
    """The per-client bucket of a query in zenoh's callback: the client chunk of a v2 key, one
    shared bucket for every v1 key (which names no client)."""
    parts = key.split("/")
    return parts[4] if len(parts) == 7 else "v1"
