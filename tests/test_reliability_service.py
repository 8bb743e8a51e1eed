"""Server admission and overload behaviour, with a slow stand-in model.

A slow model must not let work pile up: the request queue, the pending queries and each client's
rate are bounded, requests whose deadline passed are dropped before the model runs them, a
request that crashes the worker fails alone, and a client killed mid-request disturbs nobody.
Devices and server share in-memory transport sessions, except where the test is about zenoh
(a message over its size limit, a client process killed on its link): real zenoh on loopback.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest

from edgeis.client.edge import EdgeError, EdgeStub
from edgeis.encoding.still import StillEncoder
from edgeis.protocol import InferRequest, StatusCode
from edgeis.server.config import ServerConfig
from edgeis.server.segmenters import Detection
from edgeis.server.service import SegmentationServer
from edgeis.transport import (
    AsyncZenoh,
    MemoryNetwork,
    RequestTimeout,
    TransportError,
    ZenohSettings,
)
from tests.helpers import free_endpoint, greet

SERVER = "edge-rel"
GREETED = ("dev-0", "dev-1", "dev-2", "a", "b", "c", "greedy", "polite", "survivor", "doomed")


class SlowSegmenter:
    """One square per frame after ``delay_s``; records the frame ids of every batch it ran.

    A request whose source_ref is "crash" raises a RuntimeError (not a SegmenterError), as a
    decoder or model bug would.
    """

    name = "slow"
    class_names = ("background", "box")
    input_sides = (0, 0)

    def __init__(self, delay_s: float) -> None:
        self.delay_s = delay_s
        self.batches: list[list[int]] = []
        self.lock = threading.Lock()

    def segment(self, tasks):
        if any(task.source_ref == "crash" for task in tasks):
            raise RuntimeError("model bug")
        with self.lock:
            self.batches.append([task.frame_id for task in tasks])
        time.sleep(self.delay_s)
        out = []
        for task in tasks:
            mask = np.zeros(task.image.shape[:2], bool)
            mask[8:24, 8:24] = True
            out.append([Detection(class_id=1, score=0.9, mask=mask)])
        return out


def request(frame_id: int, client_id: str = "dev-1", source_ref: str = "") -> InferRequest:
    return InferRequest(
        client_id=client_id,
        frame_id=frame_id,
        capture_time_s=1.0,
        image=StillEncoder(codec="png").encode(np.full((48, 64, 3), 100, np.uint8)),
        source_ref=source_ref,
    )


@contextlib.asynccontextmanager
async def running(segmenter, *, real_zenoh: bool = False, **config):
    """(server, client, endpoint) of a server of ``segmenter``: in-memory sessions, or zenoh
    sessions on a loopback ``endpoint``."""
    endpoint = free_endpoint()
    settings = ZenohSettings.for_server(endpoint)
    if real_zenoh:
        server = SegmentationServer(ServerConfig(server_id=SERVER, zenoh=settings, **config),
                                    segmenter)  # fmt: skip
        await server.start()
        client = await AsyncZenoh.open(ZenohSettings.for_client(endpoint))
        await asyncio.sleep(0.2)  # the server's queryables reach the client
    else:
        network = MemoryNetwork()
        server = SegmentationServer(ServerConfig(server_id=SERVER, zenoh=settings, **config),
                                    segmenter, connector=network.open)  # fmt: skip
        await server.start()
        client = await network.open()
    await greet(client, SERVER, *GREETED)
    try:
        yield server, client, endpoint
    finally:
        await client.close()
        await server.close()


async def outcome(stub: EdgeStub, req: InferRequest, timeout_s: float | None = None) -> str:
    try:
        await stub.infer(SERVER, req, timeout_s=timeout_s)
    except EdgeError as error:
        return error.status.name
    except TransportError as error:
        return type(error).__name__
    return "OK"


async def test_a_slow_model_keeps_every_queue_bounded_and_drops_expired_requests():
    segmenter = SlowSegmenter(delay_s=0.25)
    # Arrival order: the requests admitted behind the first batch include short deadlines that
    # pass while it runs. The "need" order may run exactly those first, so nothing would expire.
    async with running(
        segmenter, max_batch=2, queue_capacity=4, rate_limit_per_s=None, scheduling="arrival"
    ) as (
        server,
        client,
        _,
    ):
        depths: list[int] = []

        async def sample() -> None:
            while True:
                depths.append(server.batcher.queue_depth)
                await asyncio.sleep(0.01)

        sampler = asyncio.create_task(sample())
        stubs = [EdgeStub(client, timeout_s=t) for t in (0.15, 0.6, 3.0)]
        results = await asyncio.gather(
            *(outcome(stubs[i % 3], request(i, f"dev-{i % 3}")) for i in range(30))
        )
        sampler.cancel()
        await asyncio.sleep(0.6)  # answers to clients that stopped waiting
        replies = server.replies_by_status
    ran = sorted(frame for batch in segmenter.batches for frame in batch)
    print(f"\noutcomes {sorted(set(results))}; server replies {dict(replies)}; ran {len(ran)}")
    assert max(depths) <= 4  # the queue never held more than its capacity
    assert replies[StatusCode.RESOURCE_EXHAUSTED] > 0  # ... the rest was refused at once
    assert replies[StatusCode.DEADLINE_EXCEEDED] > 0  # expired requests were dropped
    assert server.batcher.counters.expired == replies[StatusCode.DEADLINE_EXCEEDED]
    assert len(ran) == replies[StatusCode.OK] - len(GREETED)  # only what was answered OK ran
    assert all(len(batch) <= 2 for batch in segmenter.batches)
    assert set(results) <= {"OK", "RESOURCE_EXHAUSTED", "DEADLINE_EXCEEDED", "RequestTimeout"}
    assert server.batcher.queue_depth == 0 and not server._unanswered and not server._answering


async def test_the_need_order_serves_a_waiting_client_before_the_one_just_answered():
    segmenter = SlowSegmenter(delay_s=0.3)
    async with running(
        segmenter, max_batch=1, queue_capacity=8, rate_limit_per_s=None, scheduling="need"
    ) as (_, client, _):
        stub = EdgeStub(client, timeout_s=5.0)
        first = asyncio.create_task(outcome(stub, request(1, "a")))
        await asyncio.sleep(0.1)  # a's first frame is on the model
        again = asyncio.create_task(outcome(stub, request(2, "a")))
        await asyncio.sleep(0.05)
        other = asyncio.create_task(outcome(stub, request(3, "b")))  # arrives after a's second
        assert await asyncio.gather(first, again, other) == ["OK", "OK", "OK"]
    assert [batch[0] for batch in segmenter.batches] == [1, 3, 2]


async def test_pending_queries_beyond_the_bound_are_refused_at_once():
    async with running(
        SlowSegmenter(delay_s=0.3),
        max_batch=1,
        queue_capacity=64,
        max_pending_queries=8,
        rate_limit_per_s=None,
    ) as (server, client, _):
        stub = EdgeStub(client, timeout_s=10)
        results = await asyncio.gather(*(outcome(stub, request(i)) for i in range(40)))
    assert results.count("RESOURCE_EXHAUSTED") >= 30
    assert server.metrics.overloaded.value() >= 30
    assert "OK" in results


async def test_pending_payload_bytes_beyond_the_bound_are_refused_at_once():
    noise = np.random.default_rng(0).integers(0, 255, (120, 160, 3), dtype=np.uint8)
    image = StillEncoder(codec="png").encode(noise)  # about 58 KB
    big = [
        InferRequest(client_id="dev-1", frame_id=i, capture_time_s=1.0, image=image)
        for i in range(12)
    ]
    async with running(
        SlowSegmenter(delay_s=0.2),
        max_batch=1,
        max_request_bytes=100_000,
        max_pending_bytes=200_000,
        rate_limit_per_s=None,
    ) as (server, client, _):
        stub = EdgeStub(client, timeout_s=10)
        results = await asyncio.gather(*(outcome(stub, r) for r in big))
        assert server.pending == (0, 0)
    assert results.count("OK") <= 4 and results.count("RESOURCE_EXHAUSTED") >= 8


async def test_per_client_rate_limit():
    async with running(SlowSegmenter(0.0), rate_limit_per_s=2.0, rate_limit_burst=3) as (
        server,
        client,
        _,
    ):
        stub = EdgeStub(client, timeout_s=5)
        await asyncio.sleep(0.6)  # the token each Hello spent comes back
        greedy = [await outcome(stub, request(i, "greedy")) for i in range(6)]
        polite = await outcome(stub, request(0, "polite"))
        with pytest.raises(EdgeError, match="over its rate limit of 2 requests/s"):
            await stub.infer(SERVER, request(9, "greedy"))
        await asyncio.sleep(0.6)  # a token comes back after 0.5 s
        later = await outcome(stub, request(10, "greedy"))
    assert greedy[:3] == ["OK"] * 3 and set(greedy[3:]) == {"RESOURCE_EXHAUSTED"}
    assert polite == "OK" and later == "OK"
    assert server.metrics.rate_limited.value() == 4


async def test_a_request_that_crashes_the_worker_fails_alone():
    segmenter = SlowSegmenter(delay_s=0.05)
    async with running(segmenter, max_batch=4, max_wait_ms=100) as (_, client, _):
        stub = EdgeStub(client, timeout_s=5)
        results = await asyncio.gather(
            outcome(stub, request(1, "a")),
            outcome(stub, request(2, "b", source_ref="crash")),
            outcome(stub, request(3, "c")),
        )
    assert results == ["OK", "INTERNAL", "OK"]


async def test_an_oversized_message_is_dropped_by_zenoh_and_the_server_goes_on():
    async with running(SlowSegmenter(0.0), real_zenoh=True, max_request_bytes=64 * 1024) as (
        _,
        client,
        _,
    ):
        stub = EdgeStub(client, timeout_s=3)
        key = f"edgeis/v1/srv/{SERVER}/edgeis.Segmentation/Infer"
        with pytest.raises((RequestTimeout, TransportError)):
            await client.request(key, b"\x00" * (32 * 1024 * 1024), timeout_s=3)
        assert await outcome(stub, request(1)) == "OK"


KILLED_CLIENT = textwrap.dedent(
    """
    import asyncio, sys
    import numpy as np
    from edgeis.client.edge import EdgeStub
    from edgeis.encoding.still import StillEncoder
    from edgeis.protocol import InferRequest
    from edgeis.transport import AsyncZenoh, ZenohSettings

    async def main():
        zenoh = await AsyncZenoh.open(ZenohSettings.for_client(sys.argv[1]))
        await asyncio.sleep(0.3)
        stub = EdgeStub(zenoh, timeout_s=30)
        image = StillEncoder(codec="png").encode(np.zeros((48, 64, 3), np.uint8))
        request = InferRequest(client_id="doomed", frame_id=666, capture_time_s=1.0, image=image)
        task = asyncio.create_task(stub.infer("{server}", request))
        await asyncio.sleep(0.1)
        print("sent", flush=True)
        await task

    asyncio.run(main())
    """
).replace("{server}", SERVER)


async def test_a_client_killed_mid_request_disturbs_neither_the_server_nor_others(caplog):
    segmenter = SlowSegmenter(delay_s=0.4)
    async with running(segmenter, real_zenoh=True, max_batch=1) as (server, client, endpoint):
        stub = EdgeStub(client, timeout_s=5)
        doomed = subprocess.Popen(
            [sys.executable, "-c", KILLED_CLIENT, endpoint],
            stdout=subprocess.PIPE,
            env=dict(os.environ),
        )
        assert doomed.stdout is not None
        line = await asyncio.to_thread(doomed.stdout.readline)
        assert line.strip() == b"sent"
        deadline = time.monotonic() + 10
        while not any(666 in batch for batch in segmenter.batches):  # its frame is in the model
            assert time.monotonic() < deadline
            await asyncio.sleep(0.01)
        doomed.send_signal(signal.SIGKILL)
        doomed.wait(10)
        results = [await outcome(stub, request(i, "survivor")) for i in range(5)]
        await asyncio.sleep(0.5)
        assert not server._unanswered and not server._answering
    assert results == ["OK"] * 5
    # the dead one's reply went nowhere
    assert server.replies_by_status[StatusCode.OK] == 6 + len(GREETED)
    assert not [r for r in caplog.records if r.levelname in ("ERROR", "CRITICAL")]


async def test_a_batcher_that_dies_leaves_the_server_answering_unavailable():
    """If the batcher task ends on its own (a bug), the server withdraws liveliness and answers
    UNAVAILABLE instead of leaving requests unanswered until their timeout."""
    async with running(SlowSegmenter(delay_s=0.0), rate_limit_per_s=None) as (server, client, _):

        async def broken_gather():
            raise RuntimeError("batcher bug")

        server.batcher._gather = broken_gather  # the next loop turn of the batcher fails
        stub = EdgeStub(client, timeout_s=2.0)
        # The batcher was already waiting in its old gather: this request is served, and the
        # batcher's next turn fails.
        assert await outcome(stub, request(1)) == "OK"
        await asyncio.sleep(0.3)
        assert await outcome(stub, request(2)) == "UNAVAILABLE"


class PreparingSegmenter(SlowSegmenter):
    """A SlowSegmenter with the prepare hook of segmenters that open the source a request names."""

    def __init__(self) -> None:
        super().__init__(0.0)
        self.prepared: list[str] = []

    def prepare(self, source_ref: str) -> None:
        self.prepared.append(source_ref)


async def test_the_source_allow_list_refuses_other_prefixes_and_climbing_out_of_one():
    allowed = ("folder:/data/clips/",)
    segmenter = PreparingSegmenter()
    async with running(segmenter, rate_limit_per_s=None, allowed_source_refs=allowed) as (
        _,
        client,
        _endpoint,
    ):
        stub = EdgeStub(client, timeout_s=5.0)
        assert await outcome(stub, request(1, source_ref="folder:/data/clips/a")) == "OK"
        for ref in ("folder:/etc", "folder:/data/clips/../../etc"):
            assert await outcome(stub, request(2, source_ref=ref)) == "INVALID_ARGUMENT", ref
    assert segmenter.prepared == ["folder:/data/clips/a"]


async def test_by_default_no_source_is_served():
    segmenter = PreparingSegmenter()
    async with running(segmenter, rate_limit_per_s=None) as (_, client, _endpoint):
        stub = EdgeStub(client, timeout_s=5.0)
        with pytest.raises(EdgeError, match=r"^INVALID_ARGUMENT: source_ref: is not served here$"):
            await stub.infer(SERVER, request(1, source_ref="synthetic:easy:seed=5"))
        assert await outcome(stub, request(2)) == "OK"  # a request naming no source is served
    assert segmenter.prepared == []
