"""10,000 queries in flight at once against the real daemon: bounded in zenoh's callback.

A flooding device (its own identity, as the ACL of deploy/secure makes every device) sends
10,000 valid Infer queries without waiting for any reply, while a bystander device asks for one
frame after another and checks each reply against the scene's ground truth. The server's
callback lets at most ``max_pending_per_client`` of the flooder's queries (and at most
``max_pending_queries`` / ``max_pending_bytes`` of all) reach its event loop and answers the
rest at once; the bystander must keep >= 95% of its requests answered, and the server's resident
memory must stay within its pending-bytes bound of where it started.
"""

from __future__ import annotations

import asyncio
import collections
import json
import sys
import time
from pathlib import Path

import pytest

from edgeis.client.edge import EdgeError
from edgeis.transport import AsyncZenoh, TransportError, ZenohSettings
from tests.daemon_harness import HonestDevice, configured_server

FLOOD = 10_000
MAX_PENDING_BYTES = 16 * 1024 * 1024
RSS_SLACK_BYTES = 48 * 1024 * 1024  # zenoh's buffers, the allocator, the replies going out
SERVER_TOML = f"""
max_pending_queries = 1024
max_pending_bytes = {MAX_PENDING_BYTES}
max_pending_per_client = 64
allowed_source_refs = ["synthetic:"]
"""


@pytest.fixture
def server(tmp_path):
    process = configured_server(tmp_path, SERVER_TOML)
    yield process
    assert process.stop() == 0, process.text()[-3000:]


# The flooding device, in a process of its own (so the bystander's process is not the one that is
# busy): Hello, then FLOOD Infer queries sent without waiting; prints the replies' statuses.
FLOODER = r"""
import asyncio, collections, json, sys
import numpy as np
from edgeis.encoding.still import StillEncoder
from edgeis.protocol import (METHOD_INFER, SERVICE_SEGMENTATION, InferRequest, client_query_key,
                             decode_reply, encode_request)
from edgeis.transport import AsyncZenoh, ZenohSettings
from tests.helpers import greet

async def main(endpoint, count):
    noise = np.random.default_rng(1).integers(0, 255, (120, 160, 3), dtype=np.uint8)
    image = StillEncoder(codec="png").encode(noise)  # ~58 KB: 10,000 of them are 580 MB
    payloads = [encode_request(service=SERVICE_SEGMENTATION, method=METHOD_INFER, request_id=i,
                               timeout_ms=60_000, message=InferRequest(client_id="flood",
                               frame_id=i, capture_time_s=0.0, image=image))
                for i in range(count)]
    key = client_query_key("edge-0", "flood", SERVICE_SEGMENTATION, METHOD_INFER)
    async with await AsyncZenoh.open(ZenohSettings.for_client(endpoint)) as session:
        await asyncio.sleep(0.5)
        await greet(session, "edge-0", "flood")
        print("flooding", flush=True)
        replies = await asyncio.gather(*(session.request(key, p, timeout_s=120) for p in payloads),
                                       return_exceptions=True)
    statuses = collections.Counter(decode_reply(r).status.name if isinstance(r, bytes)
                                   else type(r).__name__ for r in replies)
    print(json.dumps(statuses), flush=True)

asyncio.run(main(sys.argv[1], int(sys.argv[2])))
"""


async def bystander_asks(device: HonestDevice, stop: asyncio.Event) -> collections.Counter:
    outcomes: collections.Counter = collections.Counter()
    frame = 0
    while not stop.is_set():
        try:
            await device.infer_and_check(frame % len(device.source))
            outcomes["answered"] += 1
        except (EdgeError, TransportError) as error:
            outcomes[type(error).__name__ + ": " + str(error)[:60]] += 1
        frame += 1
        await asyncio.sleep(0.02)
    return outcomes


@pytest.mark.slow
async def test_ten_thousand_queries_in_flight_stay_bounded_and_a_bystander_is_served(server):
    async with await AsyncZenoh.open(ZenohSettings.for_client(server.endpoint)) as honest:
        await asyncio.sleep(0.5)
        bystander = HonestDevice(honest, "bystander")
        await bystander.hello()
        await bystander.infer_and_check(0)  # the oracle has the scene open
        rss_before = server.rss_kib() * 1024
        flooder = await asyncio.create_subprocess_exec(
            sys.executable, "-c", FLOODER, server.endpoint, str(FLOOD),
            stdout=asyncio.subprocess.PIPE, cwd=Path(__file__).parent.parent,
        )  # fmt: skip
        assert flooder.stdout is not None
        assert (await flooder.stdout.readline()).strip() == b"flooding"
        stop = asyncio.Event()
        asking = asyncio.create_task(bystander_asks(bystander, stop))
        peak = rss_before
        started = time.monotonic()
        done = asyncio.create_task(flooder.stdout.readline())
        while not done.done():
            peak = max(peak, server.rss_kib() * 1024)
            await asyncio.sleep(0.02)
        flood_s = time.monotonic() - started
        stop.set()
        outcomes = await asking
        assert await flooder.wait() == 0
    statuses = json.loads(done.result())
    asked = sum(outcomes.values())
    print(
        f"\n{FLOOD} queries in flight answered in {flood_s:.1f} s: {statuses}; server RSS "
        f"{rss_before / 2**20:.0f} MiB, peak {peak / 2**20:.0f} MiB; bystander {dict(outcomes)}"
    )
    # every query answered: refused at once, over the flooder's rate, or (no source) invalid
    assert sum(statuses.values()) == FLOOD
    assert set(statuses) <= {"RESOURCE_EXHAUSTED", "INVALID_ARGUMENT"}
    assert statuses["RESOURCE_EXHAUSTED"] > FLOOD * 0.5
    assert peak - rss_before < MAX_PENDING_BYTES + RSS_SLACK_BYTES
    assert asked >= 10 and outcomes["answered"] >= 0.95 * asked
    assert "Traceback" not in server.text()
