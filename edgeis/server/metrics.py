"""Prometheus metrics of the edge server, served over a bounded HTTP endpoint.

``prometheus_client`` keeps the registry and renders the text exposition (it also adds the
standard ``process_*`` metrics: CPU seconds, resident memory, open files, start time).
``ServerMetrics`` holds what the server counts; ``MetricsEndpoint`` is an asyncio HTTP server
answering ``GET /metrics``. Scrape with e.g.::

    scrape_configs: [{job_name: edgeis, static_configs: [{targets: ["edge-0:9464"]}]}]

The endpoint is read-only and answers only GET of ``/metrics`` (and ``/`` for a health check);
it reads at most ``MAX_REQUEST_HEAD_BYTES`` of a request within ``READ_TIMEOUT_S`` and serves at
most ``MAX_CONNECTIONS`` at once, so a hostile scraper cannot hold the event loop (the
library's own HTTP server bounds none of these). Bind it to loopback or a management network:
its numbers (client count, load) are not for the public.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable, Sequence

import prometheus_client
from prometheus_client import CollectorRegistry, generate_latest
from prometheus_client.exposition import CONTENT_TYPE_PLAIN_0_0_4 as CONTENT_TYPE

log = logging.getLogger(__name__)

prometheus_client.disable_created_metrics()  # no *_created series: scrapers derive them

MAX_REQUEST_HEAD_BYTES = 8192
READ_TIMEOUT_S = 5.0
MAX_CONNECTIONS = 16

LATENCY_BUCKETS_S = (0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0)
BATCH_BUCKETS = (1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 64)


class Registry(CollectorRegistry):
    """A prometheus_client registry that renders itself (``render``: the text exposition,
    format 0.0.4)."""

    def render(self) -> str:
        return generate_latest(self).decode("utf-8")


class _Series:
    """One labelled prometheus_client metric called as ``inc(**labels)`` / ``observe(v,
    **labels)``, and read back (``value``, ``count``, ``total``) from its registry."""

    def __init__(self, metric: prometheus_client.metrics.MetricWrapperBase,
                 registry: CollectorRegistry, name: str) -> None:  # fmt: skip
        self._metric = metric
        self._registry = registry
        self._name = name

    def _child(self, labels: dict[str, str]) -> prometheus_client.metrics.MetricWrapperBase:
        return self._metric.labels(**labels) if labels else self._metric

    def inc(self, amount: float = 1.0, **labels: str) -> None:
        """Add ``amount`` (>= 0) to a counter."""
        self._child(labels).inc(amount)

    def observe(self, value: float, **labels: str) -> None:
        """One observation of a histogram."""
        self._child(labels).observe(value)

    def _sample(self, suffix: str, labels: dict[str, str]) -> float:
        value = self._registry.get_sample_value(self._name + suffix, labels)
        return 0.0 if value is None else value

    def value(self, **labels: str) -> float:
        """A counter's count for ``labels`` (0 before the first ``inc``)."""
        return self._sample("_total", labels)

    def count(self, **labels: str) -> int:
        """A histogram's observations for ``labels``."""
        return int(self._sample("_count", labels))

    def total(self, **labels: str) -> float:
        """The sum of a histogram's observations for ``labels``."""
        return self._sample("_sum", labels)


class ServerMetrics:
    """What the edge server counts, in its own registry (one per server, so several servers in
    one process, as in the tests, do not collide); the gauges read the live objects passed in
    when scraped.

    queue_depth / queue_capacity / in_flight / clients: callables giving the current values.
    """

    def __init__(
        self,
        *,
        queue_depth: Callable[[], float],
        queue_capacity: Callable[[], float],
        in_flight: Callable[[], float],
        clients: Callable[[], float],
    ) -> None:
        self.registry = Registry()
        reg = self.registry

        def counter(name: str, text: str, labels: Sequence[str] = ()) -> _Series:
            metric = prometheus_client.Counter(name, text, labels, registry=reg)
            return _Series(metric, reg, name)

        def histogram(name: str, text: str, buckets: Sequence[float],
                      labels: Sequence[str] = ()) -> _Series:  # fmt: skip
            metric = prometheus_client.Histogram(name, text, labels, registry=reg, buckets=buckets)
            return _Series(metric, reg, name)

        def gauge(name: str, text: str, read: Callable[[], float]) -> None:
            prometheus_client.Gauge(name, text, registry=reg).set_function(read)

        self.requests = counter(
            "edgeis_requests", "Requests answered, by method and reply status.",
            ("method", "status"),
        )  # fmt: skip
        self.latency = histogram(
            "edgeis_request_duration_seconds",
            "Time from a query's arrival to its reply, by method.", LATENCY_BUCKETS_S, ("method",),
        )  # fmt: skip
        self.queued = histogram(
            "edgeis_queue_wait_seconds", "Time an Infer request waited before its batch started.",
            LATENCY_BUCKETS_S,
        )  # fmt: skip
        self.model = histogram(
            "edgeis_batch_duration_seconds",
            "Time one batch spent in the worker thread: decode, model, contours.",
            LATENCY_BUCKETS_S,
        )
        self.batch_size = histogram("edgeis_batch_size", "Requests per model call.", BATCH_BUCKETS)
        self.rate_limited = counter(
            "edgeis_rate_limited", "Requests refused by the per-client rate limit."
        )
        self.overloaded = counter(
            "edgeis_overload_dropped",
            "Queries answered at once because too many were pending on the event loop.",
        )
        self.decode_refused = counter(
            "edgeis_decode_refused",
            "Images refused before or while decoding (too many scans, over the decode budget, "
            "the decode pool full, a decode past its deadline), by reason.",
            ("reason",),
        )
        gauge("edgeis_queue_depth", "Requests waiting for the model.", queue_depth)
        gauge("edgeis_queue_capacity", "Most requests that may wait.", queue_capacity)
        gauge("edgeis_in_flight", "Requests in the running batch.", in_flight)
        gauge("edgeis_clients", "Clients seen in the last 30 s.", clients)
        prometheus_client.ProcessCollector(registry=reg)
        prometheus_client.PlatformCollector(registry=reg)

    def request_count(self) -> float:
        """Requests answered so far, every method and status."""
        return sum(
            sample.value
            for metric in self.registry.collect()
            if metric.name == "edgeis_requests"
            for sample in metric.samples
            if sample.name == "edgeis_requests_total"
        )


class MetricsEndpoint:
    """Serves ``render()`` (a ``Registry.render``) on ``http://host:port/metrics``; use
    ``async with``.

    port 0 picks a free port (read ``port`` once started).
    """

    def __init__(self, render: Callable[[], str], *, host: str = "127.0.0.1", port: int = 0):
        self._render = render
        self._host = host
        self._port = port
        self._server: asyncio.Server | None = None
        self._slots = asyncio.Semaphore(MAX_CONNECTIONS)
        self.scrapes = 0

    @property
    def port(self) -> int:
        if self._server is None:
            raise RuntimeError("the metrics endpoint is not started")
        return int(self._server.sockets[0].getsockname()[1])

    async def start(self) -> None:
        self._server = await asyncio.start_server(self._on_connect, self._host, self._port)
        log.info("metrics on http://%s:%d/metrics", self._host, self.port)

    async def close(self) -> None:
        server, self._server = self._server, None
        if server is not None:
            server.close()
            await server.wait_closed()

    async def __aenter__(self) -> MetricsEndpoint:
        await self.start()
        return self

    async def __aexit__(self, *exc_info: object) -> None:
        await self.close()

    async def _on_connect(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        if self._slots.locked():
            writer.close()
            return
        async with self._slots:
            try:
                head = await asyncio.wait_for(self._read_head(reader), READ_TIMEOUT_S)
                status, body, content_type = self._respond(head)
                writer.write(
                    f"HTTP/1.1 {status}\r\nContent-Type: {content_type}\r\n"
                    f"Content-Length: {len(body)}\r\nConnection: close\r\n\r\n".encode("ascii")
                    + body
                )
                await asyncio.wait_for(writer.drain(), READ_TIMEOUT_S)
            except (TimeoutError, ConnectionError, asyncio.IncompleteReadError, ValueError):
                pass  # a slow, broken or hostile scraper: drop the connection
            finally:
                writer.close()

    @staticmethod
    async def _read_head(reader: asyncio.StreamReader) -> bytes:
        head = b""
        while b"\r\n\r\n" not in head and b"\n\n" not in head:
            chunk = await reader.read(1024)
            if not chunk:
                break
            head += chunk
            if len(head) > MAX_REQUEST_HEAD_BYTES:
                raise ValueError("request head too large")
        return head

    def _respond(self, head: bytes) -> tuple[str, bytes, str]:
        request_line = head.split(b"\n", 1)[0].decode("latin-1").strip()
        parts = request_line.split()
        text = "text/plain; charset=utf-8"
        if len(parts) != 3 or not parts[2].startswith("HTTP/"):
            return "400 Bad Request", b"bad request\n", text
        method, target = parts[0], parts[1].split("?", 1)[0]
        if method != "GET":
            return "405 Method Not Allowed", b"only GET\n", text
        if target == "/metrics":
            self.scrapes += 1
            return "200 OK", self._render().encode("utf-8"), CONTENT_TYPE
        if target == "/":
            return "200 OK", b"edgeis-server: see /metrics\n", text
        return "404 Not Found", b"not found\n", text
