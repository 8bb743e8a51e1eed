"""10,000+ malformed requests against the real daemon over zenoh; it keeps serving, RSS flat.

The server (``edgeis-server`` as a child process, oracle segmenter) gets every kind of
``tests.hostile_inputs`` a few hundred times, 64 at a time; each must be answered with the status
its kind allows and a detail saying what was wrong. Messages over zenoh's limit get no reply at
all (zenoh drops them before the server copies them). Then a valid Hello + Infer must come back
with the ground truth's instances (as must those of a bystander asking all along), and the
server's resident memory after the flood must be within ``RSS_GROWTH_LIMIT_KIB`` of what it was
after the first ``WARMUP`` messages.
"""

from __future__ import annotations

import asyncio
import collections
import time

import pytest

from edgeis.protocol import (
    METHOD_INFER,
    SERVICE_SEGMENTATION,
    StatusCode,
    decode_reply,
    server_query_key,
)
from edgeis.transport import AsyncZenoh, RequestTimeout, TransportError, ZenohSettings
from tests.daemon_harness import HonestDevice, configured_server
from tests.hostile_inputs import KINDS, hostile_requests

MESSAGES = 10_000
WARMUP = 1_500
WINDOW = 64
MAX_REQUEST_BYTES = 256 * 1024
RSS_GROWTH_LIMIT_KIB = 16 * 1024
ZENOH_DROPS_BYTES = 32 * 1024 * 1024

SERVER_TOML = f"""
max_request_bytes = {MAX_REQUEST_BYTES}
allowed_source_refs = ["synthetic:"]
"""


@pytest.fixture
def server(tmp_path):
    process = configured_server(tmp_path, SERVER_TOML)
    yield process
    assert process.stop() == 0, process.text()[-3000:]


async def _flood(client: AsyncZenoh, items, key: str) -> collections.Counter:
    """Send ``items`` WINDOW at a time; count (kind, status) and check each reply."""
    seen: collections.Counter = collections.Counter()
    queue = list(items)

    async def one(kind: str, payload: bytes, allowed: frozenset[StatusCode]) -> None:
        reply = decode_reply(await client.request(key, payload, timeout_s=10))
        assert reply.status in allowed, (kind, reply.status, reply.detail)
        assert reply.detail, kind
        seen[kind, reply.status.name] += 1

    for start in range(0, len(queue), WINDOW):
        await asyncio.gather(*(one(*item) for item in queue[start : start + WINDOW]))
    return seen


@pytest.mark.slow
async def test_ten_thousand_malformed_requests_leave_the_server_serving(server):
    key = server_query_key("edge-0", SERVICE_SEGMENTATION, METHOD_INFER)
    corpus = list(hostile_requests(MESSAGES, seed=7))
    async with await AsyncZenoh.open(ZenohSettings.for_client(server.endpoint)) as client:
        await asyncio.sleep(0.5)
        bystander = HonestDevice(client, "bystander")
        await bystander.hello()
        stop = asyncio.Event()
        served_meanwhile = asyncio.create_task(bystander.keep_asking(stop))
        started = time.monotonic()
        seen = await _flood(client, corpus[:WARMUP], key)
        rss_warm = server.rss_kib()
        seen += await _flood(client, corpus[WARMUP:], key)
        stop.set()
        await served_meanwhile
        # over max_request_bytes, within zenoh's limit (64 KiB more): refused with a status
        for size in (MAX_REQUEST_BYTES + 1, MAX_REQUEST_BYTES + 32 * 1024):
            reply = decode_reply(await client.request(key, b"\x00" * size, timeout_s=5))
            assert reply.status == StatusCode.RESOURCE_EXHAUSTED and "limit" in reply.detail
        # over zenoh's limit: dropped before the server copies it, no reply (the server's
        # session takes no shared memory, whose buffers would bypass the limit)
        for size in (4 * MAX_REQUEST_BYTES, ZENOH_DROPS_BYTES):
            with pytest.raises((RequestTimeout, TransportError)):
                await client.request(key, b"\x00" * size, timeout_s=3)
        elapsed = time.monotonic() - started
        await asyncio.sleep(0.5)
        rss_end = server.rss_kib()
        honest = HonestDevice(client, "honest")
        await honest.hello()
        await honest.infer_and_check(12)
    total = sum(seen.values())
    kinds = {kind for kind, _ in seen}
    print(
        f"\n{total} malformed requests of {len(kinds)} kinds in {elapsed:.1f} s; "
        f"server RSS {rss_warm} KiB after {WARMUP}, {rss_end} KiB after all "
        f"({rss_end - rss_warm:+d} KiB); a bystander got {bystander.answered} correct replies "
        "meanwhile"
    )
    assert total == MESSAGES and kinds == {kind for kind, _, _ in KINDS}
    assert bystander.answered >= 10
    assert rss_end - rss_warm < RSS_GROWTH_LIMIT_KIB
    assert "Traceback" not in server.text()
