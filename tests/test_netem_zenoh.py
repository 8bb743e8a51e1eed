"""A real zenoh query through the shaping proxy sees the emulated delay.

Two zenoh sessions in one process: a peer listening on a loopback port with a queryable,
and a client whose only endpoint is the proxy in front of it. zenoh calls block, so they
run in threads while the proxy runs on this test's event loop.
"""

from __future__ import annotations

import asyncio
import socket
import time

import pytest
import zenoh

from edgeis.netem import LinkProfile, NetworkProfile, ShapingProxy

pytestmark = pytest.mark.timeout(60)

KEY = "edgeis/test/netem/echo"
ONE_WAY_MS = 50.0


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def config(*, listen: str | None = None, connect: str | None = None) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("scouting/multicast/enabled", "false")
    if listen is not None:
        conf.insert_json5("listen/endpoints", f'["{listen}"]')
    if connect is not None:
        conf.insert_json5("mode", '"client"')
        conf.insert_json5("connect/endpoints", f'["{connect}"]')
    return conf


def reply_echo(query: zenoh.Query) -> None:
    payload = query.payload.to_bytes() if query.payload is not None else b""
    query.reply(KEY, payload)


def timed_get(session: zenoh.Session, payload: bytes) -> tuple[bytes, float]:
    """The first reply's payload and the round trip to it, s."""
    start = time.monotonic()
    for reply in session.get(KEY, payload=payload, timeout=5.0):
        if reply.ok is not None:
            return reply.ok.payload.to_bytes(), time.monotonic() - start
    raise AssertionError("no reply from the queryable")


async def test_zenoh_query_through_proxy_sees_the_delay() -> None:
    port = free_port()
    link = LinkProfile(rate_bps=None, trace=None, delay_ms=ONE_WAY_MS, queue_bytes=1 << 20)
    profile = NetworkProfile(name="delay-50ms", uplink=link, downlink=link)
    server = await asyncio.to_thread(zenoh.open, config(listen=f"tcp/127.0.0.1:{port}"))
    try:
        with server.declare_queryable(KEY, reply_echo):
            async with ShapingProxy(
                target_host="127.0.0.1", target_port=port, profile=profile, seed=0
            ) as proxy:
                conf = config(connect=f"tcp/127.0.0.1:{proxy.port}")
                client = await asyncio.to_thread(zenoh.open, conf)
                try:
                    await asyncio.to_thread(timed_get, client, b"warm-up")
                    trips = [
                        await asyncio.to_thread(timed_get, client, b"x" * 64) for _ in range(3)
                    ]
                finally:
                    await asyncio.to_thread(client.close)
                stats = proxy.stats
    finally:
        await asyncio.to_thread(server.close)
    print(
        "zenoh round trips through a 50 ms + 50 ms link:", [f"{t * 1000:.1f} ms" for _, t in trips]
    )
    assert all(payload == b"x" * 64 for payload, _ in trips)
    assert min(t for _, t in trips) >= 2 * ONE_WAY_MS / 1000
    assert max(t for _, t in trips) <= 2 * ONE_WAY_MS / 1000 + 2.0  # a hang guard only
    assert stats.connections >= 1 and stats.uplink.bytes > 0 and stats.downlink.bytes > 0
