"""The transport contract, checked against both implementations: two real zenoh sessions on
loopback (``AsyncZenoh``) and two sessions of one ``MemoryNetwork``. Every behaviour test runs on
both, so the in-memory sessions the server and device tests use cannot drift from zenoh."""

from __future__ import annotations

import asyncio
import dataclasses
import time

import pytest

from edgeis.transport import (
    AsyncZenoh,
    IncomingQuery,
    MemoryNetwork,
    NoResponder,
    QueryBounds,
    Refusal,
    RequestTimeout,
    TransportError,
    ZenohSettings,
)
from edgeis.transport.memory import intersects
from edgeis.transport.settings import tcp_host_port
from tests.helpers import free_endpoint


@pytest.fixture(params=["zenoh", "memory"])
async def pair(request):
    """(server, client): sessions that reach each other, of the implementation in the id."""
    endpoint = free_endpoint()
    if request.param == "zenoh":
        server = await AsyncZenoh.open(ZenohSettings.for_server(endpoint))
        client = await AsyncZenoh.open(ZenohSettings.for_client(endpoint))
    else:
        network = MemoryNetwork()
        server = await network.open(ZenohSettings.for_server(endpoint))
        client = await network.open(ZenohSettings.for_client(endpoint))
    yield server, client
    await client.close()
    await server.close()


async def wait_until(condition, timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError("condition not met in time")
        await asyncio.sleep(0.01)


async def test_request_reply_runs_handler_on_the_loop(pair):
    server, client = pair
    loop_thread = []

    def reverse(query: IncomingQuery) -> None:
        loop_thread.append(asyncio.get_running_loop())
        query.reply(query.payload[::-1])

    server.serve("t/echo/*", reverse)
    await asyncio.sleep(0.2)  # let the declaration reach the client
    big = bytes(range(256)) * 4000  # 1 MB
    assert await client.request("t/echo/a", b"abc", timeout_s=2) == b"cba"
    assert await client.request("t/echo/b", big, timeout_s=2) == big[::-1]
    assert loop_thread == [asyncio.get_running_loop()] * 2


async def test_request_times_out_when_the_reply_is_late(pair):
    server, client = pair
    held: list[IncomingQuery] = []
    server.serve("t/slow/*", held.append)
    await asyncio.sleep(0.2)
    started = time.monotonic()
    with pytest.raises(RequestTimeout, match=r"within 0\.300 s"):
        await client.request("t/slow/x", b"", timeout_s=0.3)
    assert 0.25 <= time.monotonic() - started < 1.0
    assert len(held) == 1
    held[0].reply(b"too late")  # replying after the querier gave up is harmless


async def test_request_without_server_fails_fast(pair):
    _, client = pair
    started = time.monotonic()
    with pytest.raises(NoResponder):
        await client.request("t/nobody/x", b"", timeout_s=3)
    assert time.monotonic() - started < 1.5


async def test_liveliness_and_publish_reach_the_other_session(pair):
    server, client = pair
    events: list[tuple[str, bool]] = []
    samples: list[tuple[str, bytes]] = []
    server.declare_liveliness("t/alive/s1")
    client.watch_liveliness("t/alive/*", lambda key, alive: events.append((key, alive)))
    client.subscribe("t/stats/*", lambda key, payload: samples.append((key, payload)))
    await wait_until(lambda: events == [("t/alive/s1", True)])
    await asyncio.sleep(0.1)
    server.publish("t/stats/s1", b"load")
    await wait_until(lambda: samples == [("t/stats/s1", b"load")])
    await server.close()
    await wait_until(lambda: events[-1] == ("t/alive/s1", False))


async def test_concurrent_requests_each_get_their_own_reply(pair):
    """Replies given in the reverse order of arrival still reach the request they answer."""
    server, client = pair
    held: list[IncomingQuery] = []
    server.serve("t/many/*", held.append)
    await asyncio.sleep(0.2)
    asks = [asyncio.ensure_future(client.request(f"t/many/{i}", b"%d" % i, timeout_s=3))
            for i in range(40)]  # fmt: skip
    await wait_until(lambda: len(held) == 40)
    assert [q.key for q in held] == [f"t/many/{i}" for i in range(40)]  # in the order sent
    for query in reversed(held):
        query.reply(query.payload * 2)
    assert await asyncio.gather(*asks) == [b"%d" % i * 2 for i in range(40)]


async def test_only_the_first_reply_counts_and_a_session_reaches_its_own_keys(pair):
    server, client = pair

    def twice(query: IncomingQuery) -> None:
        query.reply(b"first")
        query.reply(b"second")

    server.serve("t/twice/*", twice)
    await asyncio.sleep(0.2)
    assert await client.request("t/twice/a", b"", timeout_s=2) == b"first"
    assert await server.request("t/twice/b", b"", timeout_s=2) == b"first"
    assert client.session_id != server.session_id


async def test_a_query_pending_when_its_server_closes_ends_at_once(pair):
    server, client = pair
    held: list[IncomingQuery] = []
    server.serve("t/held/*", held.append)
    await asyncio.sleep(0.2)
    asked = asyncio.ensure_future(client.request("t/held/a", b"", timeout_s=5))
    await wait_until(lambda: len(held) == 1)
    started = time.monotonic()
    await server.close()
    with pytest.raises(NoResponder):
        await asked
    assert time.monotonic() - started < 1.5


async def test_samples_reach_only_matching_subscribers_and_withdrawn_tokens_are_heard(pair):
    server, client = pair
    samples: list[tuple[str, bytes]] = []
    events: list[tuple[str, bool]] = []
    client.subscribe("t/s/*/load", lambda key, payload: samples.append((key, payload)))
    client.watch_liveliness("t/up/**", lambda key, alive: events.append((key, alive)))
    await asyncio.sleep(0.2)
    withdraw = server.declare_liveliness("t/up/a/b")
    server.publish("t/s/x/other", b"no")
    server.publish("t/s/x/load", b"yes")
    await wait_until(lambda: samples == [("t/s/x/load", b"yes")] and len(events) == 1)
    withdraw()
    withdraw()  # a second call does nothing
    await wait_until(lambda: events == [("t/up/a/b", True), ("t/up/a/b", False)])


def refuse(why: Refusal, payload: bytes) -> bytes:
    return f"refused {why.name} after reading {len(payload)} bytes".encode()


async def test_queries_beyond_the_bounds_are_answered_in_the_callback(pair):
    server, client = pair
    held: list[IncomingQuery] = []
    bounds = QueryBounds(
        max_queries=3, max_bytes=10_000, max_payload_bytes=5_000, refuse=refuse,
        max_per_source=2, source_of=lambda key: key.rsplit("/", 1)[-1],
    )  # fmt: skip
    server.serve("bounded/*", held.append, bounds=bounds)
    await asyncio.sleep(0.2)

    def ask(source: str, size: int = 10):
        return client.request(f"bounded/{source}", b"x" * size, timeout_s=3)

    waiting = [asyncio.ensure_future(ask(s)) for s in ("a", "a", "a", "b", "c")]
    await asyncio.sleep(0.5)
    assert sorted(q.key for q in held) == ["bounded/a", "bounded/a", "bounded/b"]
    assert server.waiting_queries == (3, 30)
    too_large = await ask("d", 6_000)
    assert too_large == b"refused TOO_LARGE after reading 6000 bytes"
    for query in held:
        query.reply(b"ok")
    answers = await asyncio.gather(*waiting)
    assert sorted(answers) == [b"ok", b"ok", b"ok",
                               b"refused OVERLOADED after reading 10 bytes",
                               b"refused SOURCE_OVERLOADED after reading 10 bytes"]  # fmt: skip
    assert server.waiting_queries == (0, 0)
    refused = server.refused_queries()
    assert refused == {Refusal.TOO_LARGE: 1, Refusal.OVERLOADED: 1, Refusal.SOURCE_OVERLOADED: 1}
    held.clear()
    big = [asyncio.ensure_future(ask(s, 4_000)) for s in ("e", "f", "g")]
    await asyncio.sleep(0.5)
    assert len(held) == 2  # the third would take the waiting bytes past 10,000
    for query in held:
        query.reply(b"ok")
    assert (await asyncio.gather(*big)).count(b"ok") == 2


def test_settings_build_zenoh_config_and_reject_bad_endpoints():
    settings = ZenohSettings.for_server("tcp/127.0.0.1:7447")
    config = settings.to_zenoh_config()
    assert '"tcp/127.0.0.1:7447"' in config.get_json("listen/endpoints")
    assert config.get_json("scouting/multicast/enabled") == "false"
    with pytest.raises(ValueError, match="tcp/HOST:PORT"):
        ZenohSettings(connect=("localhost",))
    with pytest.raises(ValueError, match="mode"):
        ZenohSettings(mode="broker")  # type: ignore[arg-type]
    assert tcp_host_port("tcp/127.0.0.1:7447") == ("127.0.0.1", 7447)
    with pytest.raises(ValueError, match="tcp/HOST:PORT"):
        tcp_host_port("udp/127.0.0.1:7447")


def test_a_zenoh_config_file_sets_the_session_and_flags_override_it(tmp_path):
    """``--zenoh-config`` (deploy/zenoh/edge-server.json5: a client of the site router) is not
    overwritten by the entry point's defaults; flags given on the command line still win."""
    import argparse
    from pathlib import Path

    from edgeis.transport.settings import add_zenoh_arguments, zenoh_settings_from_args

    deploy = Path(__file__).resolve().parents[1] / "deploy" / "zenoh" / "edge-server.json5"
    parser = argparse.ArgumentParser()
    add_zenoh_arguments(parser)
    base = ZenohSettings.for_server("tcp/0.0.0.0:7447")
    from_file = zenoh_settings_from_args(parser.parse_args(["--zenoh-config", str(deploy)]), base)
    config = from_file.to_zenoh_config()
    assert config.get_json("mode") == '"client"'
    assert '"tcp/127.0.0.1:7447"' in config.get_json("connect/endpoints")
    assert "0.0.0.0" not in config.get_json("listen/endpoints")
    overridden = zenoh_settings_from_args(
        parser.parse_args(["--zenoh-config", str(deploy), "--mode", "peer"]), base
    )
    assert overridden.to_zenoh_config().get_json("mode") == '"peer"'
    # Without a file, unset fields take the project's defaults, not zenoh's (multicast on).
    plain = ZenohSettings().to_zenoh_config()
    assert plain.get_json("scouting/multicast/enabled") == "false"
    assert plain.get_json("mode") == '"peer"'


def test_key_expressions_intersect_as_in_zenoh():
    assert intersects("a/*/c", "a/b/c") and intersects("a/**", "a") and intersects("a/**", "a/b/c")
    assert intersects("**/c", "a/b/c") and intersects("a/*/c", "a/**")
    assert not intersects("a/*", "a/b/c") and not intersects("a/*/c", "a/b/d")
    with pytest.raises(ValueError, match="invalid key expression 'a//b'"):
        intersects("a//b", "a/b")


async def test_memory_sessions_drop_messages_over_the_receivers_limit():
    """As zenoh drops a message over its ``max_message_bytes`` (here, every time)."""
    network = MemoryNetwork()
    limited = dataclasses.replace(ZenohSettings.for_server(), max_message_bytes=4096)
    async with await network.open(limited) as server, await network.open() as client:
        server.serve("t/echo", lambda query: query.reply(query.payload))
        assert await client.request("t/echo", b"x" * 4096, timeout_s=1) == b"x" * 4096
        with pytest.raises(RequestTimeout):
            await client.request("t/echo", b"x" * 4097, timeout_s=0.2)
    with pytest.raises(TransportError, match="closed"):
        await client.request("t/echo", b"", timeout_s=1)
