"""The Prometheus endpoint: exposition format, HTTP behaviour, the server's metrics, JSON logs."""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import re

import numpy as np

from edgeis.client.edge import EdgeError, EdgeStub
from edgeis.encoding.still import StillEncoder
from edgeis.protocol import Hello, ImagePayload, InferRequest
from edgeis.runtime import setup_logging
from edgeis.server.config import ServerConfig
from edgeis.server.daemon import build_parser, config_from_args
from edgeis.server.metrics import CONTENT_TYPE, MetricsEndpoint, ServerMetrics
from edgeis.server.service import SegmentationServer
from edgeis.transport import MemoryNetwork, ZenohSettings
from tests.helpers import CornerSquareSegmenter, free_endpoint

SAMPLE = re.compile(r'^[a-zA-Z_:][a-zA-Z0-9_:]*(\{([a-zA-Z_]+="([^"\\]|\\.)*",?)*\})? \S+$')


def parse(text: str) -> dict[str, float]:
    """Sample lines as {'name{labels}': value}; asserts every line is well formed."""
    samples = {}
    for line in text.splitlines():
        if line.startswith("#"):
            assert re.match(r"^# (HELP|TYPE) [a-zA-Z_:][a-zA-Z0-9_:]* .+$", line), line
            continue
        assert SAMPLE.match(line), line
        name, value = line.rsplit(" ", 1)
        samples[name] = float(value)
    return samples


def test_exposition_format():
    depth = [3]
    metrics = ServerMetrics(
        queue_depth=lambda: depth[0], queue_capacity=lambda: 32, in_flight=lambda: 0,
        clients=lambda: 2,
    )  # fmt: skip
    metrics.requests.inc(method="Infer", status="OK")
    metrics.requests.inc(2, method="Infer", status='we"ird\n')
    for value in (0.0005, 0.5, 50.0):
        metrics.latency.observe(value, method="Infer")
    depth[0] = 5
    text = metrics.registry.render()
    samples = parse(text)
    assert "# TYPE edgeis_request_duration_seconds histogram" in text
    assert samples['edgeis_requests_total{method="Infer",status="OK"}'] == 1
    assert samples['edgeis_requests_total{method="Infer",status="we\\"ird\\n"}'] == 2
    bucket = 'edgeis_request_duration_seconds_bucket{le="%s",method="Infer"}'
    assert samples[bucket % "0.001"] == 1 and samples[bucket % "1.0"] == 2
    assert samples[bucket % "+Inf"] == 3
    assert samples['edgeis_request_duration_seconds_count{method="Infer"}'] == 3
    assert samples["edgeis_queue_depth"] == 5  # read when scraped
    assert samples["edgeis_clients"] == 2
    assert samples["process_resident_memory_bytes"] > 1e6  # the library's process metrics
    assert "process_cpu_seconds_total" in samples
    assert not any(name.endswith("_created") for name in samples)
    assert metrics.requests.value(method="Infer", status="OK") == 1
    assert metrics.latency.count(method="Infer") == 3
    assert metrics.request_count() == 3


async def http(port: int, raw: bytes) -> tuple[str, bytes]:
    reader, writer = await asyncio.open_connection("127.0.0.1", port)
    writer.write(raw)
    await writer.drain()
    response = await asyncio.wait_for(reader.read(), 5)
    writer.close()
    head, _, body = response.partition(b"\r\n\r\n")
    return head.decode("latin-1"), body


async def test_endpoint_answers_get_only_and_survives_hostile_scrapers():
    async with MetricsEndpoint(lambda: "x 1\n") as endpoint:
        port = endpoint.port
        idle_reader, idle_writer = await asyncio.open_connection("127.0.0.1", port)  # says nothing
        head, body = await http(port, b"GET /metrics HTTP/1.1\r\nHost: x\r\n\r\n")
        assert head.startswith("HTTP/1.1 200") and f"Content-Type: {CONTENT_TYPE}" in head
        assert body == b"x 1\n"
        assert (await http(port, b"GET /other HTTP/1.1\r\n\r\n"))[0].startswith("HTTP/1.1 404")
        assert (await http(port, b"POST /metrics HTTP/1.1\r\n\r\n"))[0].startswith("HTTP/1.1 405")
        assert (await http(port, b"\x00\xff garbage\r\n\r\n"))[0].startswith("HTTP/1.1 400")
        head, _ = await http(port, b"GET /metrics HTTP/1.1\r\nX: " + b"a" * 20000 + b"\r\n\r\n")
        assert head == ""  # an oversized request head is dropped
        assert endpoint.scrapes == 1
        idle_writer.close()
        del idle_reader


async def test_server_metrics_count_requests_batches_and_latency():
    network = MemoryNetwork()
    config = ServerConfig(server_id="edge-m", metrics_port=0)
    async with (
        SegmentationServer(config, CornerSquareSegmenter(), connector=network.open) as server,
        await network.open() as client,
    ):
        stub = EdgeStub(client, timeout_s=5)
        hello = Hello(client_id="d", fx=1, fy=1, cx=0, cy=0, width=32, height=24, fps=30)
        await stub.hello("edge-m", hello)
        image = StillEncoder(codec="png").encode(np.zeros((24, 32, 3), np.uint8))
        for i in range(3):
            req = InferRequest(client_id="d", frame_id=i, capture_time_s=0.0, image=image)
            await stub.infer("edge-m", req)
        bad = ImagePayload(codec="jpeg", width=32, height=24, data=b"junk")
        with contextlib.suppress(EdgeError):
            await stub.infer(
                "edge-m", InferRequest(client_id="d", frame_id=9, capture_time_s=0.0, image=bad)
            )
        assert server.metrics_endpoint is not None
        _, body = await http(server.metrics_endpoint.port, b"GET /metrics HTTP/1.1\r\n\r\n")
    samples = parse(body.decode())
    assert samples['edgeis_requests_total{method="Infer",status="OK"}'] == 3
    assert samples['edgeis_requests_total{method="Infer",status="INVALID_ARGUMENT"}'] == 1
    assert samples['edgeis_requests_total{method="Hello",status="OK"}'] == 1
    assert samples['edgeis_request_duration_seconds_count{method="Infer"}'] == 4
    assert samples["edgeis_batch_size_count"] == 3 and samples["edgeis_batch_size_sum"] == 3
    assert samples["edgeis_batch_duration_seconds_count"] == 3
    assert samples["edgeis_queue_wait_seconds_count"] == 3
    assert samples["edgeis_queue_depth"] == 0 and samples["edgeis_queue_capacity"] == 32
    assert samples["edgeis_clients"] == 1
    assert samples["process_resident_memory_bytes"] > 10e6


def test_daemon_flags():
    parser = build_parser()
    config = config_from_args(
        parser.parse_args(
            ["--metrics-port", "9464", "--metrics-host", "0.0.0.0", "--rate-limit", "0"]
        )
    )
    assert (config.metrics_port, config.metrics_host, config.rate_limit_per_s) == (
        9464,
        "0.0.0.0",
        None,
    )
    assert config_from_args(parser.parse_args(["--rate-limit", "5"])).rate_limit_per_s == 5.0
    assert config_from_args(parser.parse_args([])).metrics_port is None
    sized = config_from_args(parser.parse_args(["--min-size", "320", "--max-size", "427"]))
    assert (sized.segmenter.min_size, sized.segmenter.max_size) == (320, 427)
    assert config_from_args(parser.parse_args([])).segmenter.min_size is None


def test_json_log_lines_carry_structured_fields(capsys):
    root = logging.getLogger()
    saved = (root.handlers[:], root.level)
    try:
        setup_logging("info", json_lines=True)
        logging.getLogger("edgeis.server.service").info(
            "hello from %s", "cam-1", extra={"fields": {"event": "hello", "client": "cam-1"}}
        )
    finally:
        root.handlers[:], _ = saved
        root.setLevel(saved[1])
    line = capsys.readouterr().err.strip().splitlines()[-1]
    entry = json.loads(line)
    assert entry["msg"] == "hello from cam-1" and entry["level"] == "info"
    assert entry["event"] == "hello" and entry["client"] == "cam-1"
    assert entry["logger"] == "edgeis.server.service" and entry["t"] > 0


async def test_a_metrics_port_in_use_fails_the_start_and_leaves_no_session_open():
    import socket

    import pytest

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        endpoint = free_endpoint()
        config = ServerConfig(
            server_id="edge-p", zenoh=ZenohSettings.for_server(endpoint), metrics_port=port
        )
        server = SegmentationServer(config, CornerSquareSegmenter())
        with pytest.raises(OSError):
            await server.start()
        assert server._transport is None  # the session opened first was closed again
        second = SegmentationServer(  # and its listen endpoint is free for the next start
            ServerConfig(server_id="edge-p", zenoh=ZenohSettings.for_server(endpoint)),
            CornerSquareSegmenter(),
        )
        await second.start()
        await second.close()
