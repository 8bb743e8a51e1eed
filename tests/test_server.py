"""The segmentation service over in-memory transport sessions, with a counting segmenter in place
of a model."""

from __future__ import annotations

import asyncio
import dataclasses
import math
import threading
import time

import msgpack
import numpy as np
import pytest

from edgeis.client.edge import EdgeError, EdgeStub
from edgeis.encoding.still import StillEncoder
from edgeis.masks import rings_to_mask
from edgeis.protocol import (
    METHOD_INFER,
    SERVICE_SEGMENTATION,
    Hello,
    ImagePayload,
    InferRequest,
    StatusCode,
    decode_reply,
    decode_stats,
    server_query_key,
    server_stats_key,
)
from edgeis.server.config import ServerConfig
from edgeis.server.segmenters import Detection, SegmenterError
from edgeis.server.service import SegmentationServer
from edgeis.transport import MemoryNetwork, RequestTimeout, Transport
from tests.helpers import greet

SERVER = "edge-test"


class SquareSegmenter:
    """Finds one 'box' square at (10..29, 20..39) in every frame; records each call's batch."""

    name = "square"
    class_names = ("background", "box")
    input_sides = (0, 0)

    def __init__(self, delay_s: float = 0.0) -> None:
        self.calls: list[int] = []
        self.threads: set[str] = set()
        self.delay_s = delay_s

    def segment(self, tasks):
        self.calls.append(len(tasks))
        self.threads.add(threading.current_thread().name)
        time.sleep(self.delay_s)
        out = []
        for task in tasks:
            if task.source_ref == "bad":
                raise SegmenterError("bad source_ref")
            mask = np.zeros(task.image.shape[:2], bool)
            mask[20:40, 10:30] = True
            out.append([Detection(class_id=1, score=0.9, mask=mask)])
        return out


def frame_request(frame_id: int, source_ref: str = "") -> InferRequest:
    image = np.full((64, 80, 3), 127, np.uint8)
    return InferRequest(
        client_id="dev-1",
        frame_id=frame_id,
        capture_time_s=1.0,
        image=StillEncoder(codec="png").encode(image),
        source_ref=source_ref,
    )


async def start(segmenter, **config):
    network = MemoryNetwork()
    server = SegmentationServer(
        ServerConfig(server_id=SERVER, stats_period_s=0.1, **config),
        segmenter,
        connector=network.open,
    )
    await server.start()
    client = await network.open()
    await greet(client, SERVER, "dev-1")
    return server, client


@pytest.fixture
async def square_server(request):
    params = getattr(request, "param", {})
    segmenter = SquareSegmenter(delay_s=params.pop("delay_s", 0.0))
    server, client = await start(segmenter, **params)
    yield server, client, segmenter
    await client.close()
    await server.close()


@pytest.mark.parametrize("square_server", [{"max_batch": 4, "max_wait_ms": 50}], indirect=True)
async def test_concurrent_requests_are_batched_and_answered(square_server):
    _, client, segmenter = square_server
    stub = EdgeStub(client, timeout_s=5)
    segmenter.input_sides = (32, 40)  # what its model resizes frames to
    hello = await stub.hello(
        SERVER, Hello(client_id="dev-1", fx=500, fy=500, cx=40, cy=32, width=80, height=64, fps=30)
    )
    assert hello.model_name == "square" and hello.class_names == ("background", "box")
    assert (hello.input_min_side, hello.input_max_side) == (32, 40)
    assert "jpeg" in hello.codecs and hello.max_batch == 4
    exchanges = await asyncio.gather(*(stub.infer(SERVER, frame_request(i)) for i in range(8)))
    assert sum(segmenter.calls) == 8
    assert len(segmenter.calls) <= math.ceil(8 / 4)
    assert all(t.startswith("segmenter") for t in segmenter.threads)
    for i, exchange in enumerate(exchanges):
        reply = exchange.reply
        assert reply.frame_id == i and reply.server_id == SERVER
        (instance,) = reply.instances
        assert instance.class_id == 1 and instance.box == (10.0, 20.0, 30.0, 40.0)
        mask = rings_to_mask(instance.rings, 64, 80)
        assert mask.sum() == 400 and mask[20:40, 10:30].all()
        assert reply.timings.batch_size in (1, 2, 3, 4) and reply.timings.model_ms >= 0
        assert exchange.bytes_up > 0 and exchange.bytes_down > 0


@pytest.mark.parametrize(
    "square_server", [{"max_batch": 1, "queue_capacity": 1, "delay_s": 0.3}], indirect=True
)
async def test_full_queue_answers_resource_exhausted(square_server):
    _, client, _ = square_server
    stub = EdgeStub(client, timeout_s=5)
    results = await asyncio.gather(
        *(stub.infer(SERVER, frame_request(i)) for i in range(4)), return_exceptions=True
    )
    statuses = [r.status for r in results if isinstance(r, EdgeError)]
    assert StatusCode.RESOURCE_EXHAUSTED in statuses
    assert sum(not isinstance(r, Exception) for r in results) >= 1


@pytest.mark.parametrize(
    "square_server", [{"max_batch": 1, "queue_capacity": 8, "delay_s": 0.4}], indirect=True
)
async def test_late_requests_answer_deadline_exceeded_without_running(square_server):
    _, client, segmenter = square_server
    patient = EdgeStub(client, timeout_s=5)
    hasty = EdgeStub(client, timeout_s=0.2)
    first = asyncio.create_task(patient.infer(SERVER, frame_request(1)))
    await asyncio.sleep(0.05)
    late = asyncio.create_task(hasty.infer(SERVER, frame_request(2)))
    await first
    with pytest.raises(RequestTimeout):  # the client stops waiting when its deadline passes
        await late
    await asyncio.sleep(0.5)
    assert segmenter.calls == [1]  # the late request never reached the model
    assert server_replies(square_server[0], StatusCode.DEADLINE_EXCEEDED) == 1


def server_replies(server: SegmentationServer, status: StatusCode) -> int:
    return server.replies_by_status[status]


async def raw(client: Transport, payload: bytes):
    key = server_query_key(SERVER, SERVICE_SEGMENTATION, METHOD_INFER)
    return decode_reply(await client.request(key, payload, timeout_s=3))


async def test_bad_requests_get_clear_errors_and_the_server_keeps_serving(square_server):
    _, client, _ = square_server
    garbage = await raw(client, b"\xc1not msgpack")
    assert garbage.status == StatusCode.INVALID_ARGUMENT and garbage.detail
    wrong_version = msgpack.packb(
        {"v": 99, "svc": SERVICE_SEGMENTATION, "m": METHOD_INFER, "id": 7, "to": 1000.0, "b": {}}
    )
    reply = await raw(client, wrong_version)
    assert reply.status == StatusCode.VERSION_MISMATCH and reply.request_id == 7
    stub = EdgeStub(client, timeout_s=3)
    broken = InferRequest(
        client_id="dev-1",
        frame_id=1,
        capture_time_s=0.0,
        image=ImagePayload(codec="jpeg", width=80, height=64, data=b"nope"),
    )
    with pytest.raises(EdgeError, match="INVALID_ARGUMENT: image: image data is not a valid jpeg"):
        await stub.infer(SERVER, broken)
    with pytest.raises(EdgeError, match="bad source_ref"):
        await stub.infer(SERVER, frame_request(1, source_ref="bad"))
    wrong_size = ImagePayload(codec="png", width=81, height=64, data=frame_request(1).image.data)
    with pytest.raises(EdgeError, match="declares 81x64"):
        await stub.infer(
            SERVER,
            InferRequest(client_id="dev-1", frame_id=1, capture_time_s=0.0, image=wrong_size),
        )
    huge = dataclasses.replace(frame_request(1), result_width=8000, result_height=6400)
    with pytest.raises(EdgeError, match="result size is 8000x6400, the limit is 1920x1080"):
        await stub.infer(SERVER, huge)  # masks that large would cost the server as such a frame
    ok = await stub.infer(SERVER, frame_request(5))
    assert ok.reply.frame_id == 5


async def test_stats_are_published(square_server):
    _, client, _ = square_server
    received = []
    client.subscribe(server_stats_key(SERVER), lambda key, payload: received.append(payload))
    await EdgeStub(client, timeout_s=3).infer(SERVER, frame_request(1))
    await asyncio.sleep(0.35)
    stats = decode_stats(received[-1])
    assert stats.server_id == SERVER and stats.requests_total >= 1
    assert stats.batches_total >= 1 and stats.clients == 1


async def test_close_answers_pending_requests_unavailable():
    server, client = await start(SquareSegmenter(delay_s=0.5), max_batch=1)
    stub = EdgeStub(client, timeout_s=5)
    pending = [asyncio.create_task(stub.infer(SERVER, frame_request(i))) for i in range(3)]
    await asyncio.sleep(0.1)
    await server.close()
    results = await asyncio.gather(*pending, return_exceptions=True)
    await client.close()
    assert any(isinstance(r, EdgeError) and r.status == StatusCode.UNAVAILABLE for r in results)
