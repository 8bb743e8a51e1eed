"""The shaping proxy on the real clock, over loopback TCP.

Wall-clock figures use the issue's tolerances (1 MB burst 0.82 s +- 5 %, small message
20 ms +- 2 ms, trace rate +- 5 %); the small-message check takes the median of 20 sends so
that one scheduling hiccup of a loaded machine does not decide it, and every send must take
at least the configured delay (the emulator never delivers early).
"""

from __future__ import annotations

import asyncio
import random
import statistics
import time
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path

import pytest

from edgeis.netem import LinkProfile, LossModel, NetworkProfile, ShapingProxy, load_trace
from edgeis.netem.profiles import NO_QUEUE_LIMIT

pytestmark = pytest.mark.timeout(60)


class Recorder:
    """A TCP server that records when each chunk of bytes arrives."""

    def __init__(self) -> None:
        self.arrivals: list[tuple[float, int]] = []  # (time.monotonic() s, bytes)
        self.connected = asyncio.Event()
        self._changed = asyncio.Event()
        self.writers: list[asyncio.StreamWriter] = []
        self.data = bytearray()

    @property
    def received(self) -> int:
        return sum(n for _, n in self.arrivals)

    async def handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.writers.append(writer)
        self.connected.set()
        while data := await reader.read(1 << 16):
            self.arrivals.append((time.monotonic(), len(data)))
            self.data += data
            self._changed.set()
        writer.close()

    async def wait_for(self, total: int, timeout_s: float = 10.0) -> float:
        """Wait until ``total`` bytes arrived; the arrival time of the last one."""
        async with asyncio.timeout(timeout_s):
            while self.received < total:
                self._changed.clear()
                await self._changed.wait()
        return self.arrivals[-1][0]


def symmetric(link: LinkProfile) -> NetworkProfile:
    return NetworkProfile(name="test", uplink=link, downlink=link)


TEN_MBIT_20MS = symmetric(
    LinkProfile(rate_bps=10e6, trace=None, delay_ms=20.0, queue_bytes=2_000_000)
)


@asynccontextmanager
async def shaped_connection(
    profile: NetworkProfile,
) -> AsyncIterator[tuple[Recorder, ShapingProxy, asyncio.StreamWriter]]:
    """A recorder behind a proxy, and a client connection through it (settled for 50 ms)."""
    recorder = Recorder()
    server = await asyncio.start_server(recorder.handle, "127.0.0.1", 0)
    port = server.sockets[0].getsockname()[1]
    try:
        async with ShapingProxy(
            target_host="127.0.0.1", target_port=port, profile=profile, seed=0
        ) as proxy:
            _, writer = await asyncio.open_connection("127.0.0.1", proxy.port)
            await asyncio.wait_for(recorder.connected.wait(), 5.0)
            await asyncio.sleep(0.05)
            try:
                yield recorder, proxy, writer
            finally:
                writer.close()
    finally:
        server.close()
        for recorder_writer in recorder.writers:
            recorder_writer.close()
        await server.wait_closed()


async def test_one_megabyte_burst_through_proxy_takes_0_82_s() -> None:
    async with shaped_connection(TEN_MBIT_20MS) as (recorder, proxy, writer):
        start = time.monotonic()
        writer.write(bytes(1_000_000))
        await writer.drain()
        elapsed = await recorder.wait_for(1_000_000) - start
        print(f"1 MB burst at 10 Mbit/s, 20 ms: {elapsed:.4f} s")
        assert elapsed == pytest.approx(0.82, rel=0.05)
        stats = proxy.stats
        assert stats.uplink.bytes == 1_000_000
        assert stats.uplink.packets >= 667  # each socket read ends in a short packet
        assert stats.uplink.retransmissions == 0 and stats.downlink.bytes == 0
        assert stats.connections == 1


async def test_small_message_through_proxy_takes_20_ms() -> None:
    async with shaped_connection(TEN_MBIT_20MS) as (recorder, _, writer):
        delays = []
        for i in range(20):
            start = time.monotonic()
            writer.write(b"m" * 100)
            delays.append(await recorder.wait_for(100 * (i + 1)) - start)
            await asyncio.sleep(0.01)
        ms = sorted(d * 1000 for d in delays)
        print(
            f"small message: median {statistics.median(ms):.2f} ms, range {ms[0]:.2f}-{ms[-1]:.2f}"
        )
        assert statistics.median(ms) == pytest.approx(20.0, abs=2.0)
        assert ms[0] >= 20.0


async def test_trace_through_proxy_plays_at_its_rate(tmp_path: Path) -> None:
    # 500 ms period: 2 opportunities per ms for 100 ms, then one per 2 ms (9.6 Mbit/s mean).
    times = [ms for ms in range(100) for _ in range(2)] + list(range(100, 500, 2))
    path = tmp_path / "bursty.up"
    path.write_text("".join(f"{ms}\n" for ms in times[1:]) + "500\n")
    trace = load_trace(path)
    link = LinkProfile(rate_bps=None, trace=trace, delay_ms=0.0, queue_bytes=NO_QUEUE_LIMIT)
    window_s = 2.0
    async with shaped_connection(symmetric(link)) as (recorder, _, writer):
        start = time.monotonic()
        writer.write(bytes(6_000_000))
        await asyncio.sleep(window_s + 0.1)
        got = sum(n for t, n in recorder.arrivals if t - start <= window_s)
    rate_bps = got * 8 / window_s
    print(f"trace via proxy: {rate_bps / 1e6:.3f} Mbit/s, trace {trace.mean_rate_bps / 1e6:.3f}")
    assert rate_bps == pytest.approx(trace.mean_rate_bps, rel=0.05)


async def test_outage_holds_bytes_and_releases_them() -> None:
    async with shaped_connection(TEN_MBIT_20MS) as (recorder, proxy, writer):
        await proxy.set_outage(0.3)
        start = time.monotonic()
        writer.write(b"x" * 100)
        held = await recorder.wait_for(100) - start
        start = time.monotonic()
        writer.write(b"y" * 100)
        after = await recorder.wait_for(200) - start
    print(f"outage 0.3 s: first message {held * 1000:.1f} ms, next {after * 1000:.1f} ms")
    # Never early; the upper bounds only guard against a hang (the exact delays are checked on
    # a virtual clock in test_netem_link; wall-clock accuracy belongs to a benchmark).
    assert 0.3 + 0.020 <= held <= 0.3 + 0.020 + 1.0
    assert 0.020 <= after <= 0.020 + 1.0


async def test_lossy_jittery_link_delivers_every_byte_in_order() -> None:
    link = LinkProfile(
        rate_bps=20e6,
        trace=None,
        delay_ms=5.0,
        jitter_ms=5.0,
        loss=LossModel.bernoulli(0.02),
        queue_bytes=100_000,
    )
    payload = random.Random(0).randbytes(300_000)
    async with shaped_connection(symmetric(link)) as (recorder, proxy, writer):
        writer.write(payload)
        await recorder.wait_for(len(payload))
        stats = proxy.stats.uplink
    assert bytes(recorder.data) == payload
    assert stats.retransmissions == stats.losses > 0
    assert stats.queue_high_water_bytes <= 100_000


async def test_round_trip_through_proxy_pays_both_delays() -> None:
    async def echo(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        while data := await reader.read(1 << 16):
            writer.write(data)
            await writer.drain()
        writer.close()

    server = await asyncio.start_server(echo, "127.0.0.1", 0)
    port = server.sockets[0].getsockname()[1]
    profile = NetworkProfile(
        name="asym",
        uplink=LinkProfile(rate_bps=None, trace=None, delay_ms=30.0, queue_bytes=1 << 20),
        downlink=LinkProfile(rate_bps=None, trace=None, delay_ms=10.0, queue_bytes=1 << 20),
    )
    async with (
        server,
        ShapingProxy(target_host="127.0.0.1", target_port=port, profile=profile, seed=0) as proxy,
    ):
        reader, writer = await asyncio.open_connection("127.0.0.1", proxy.port)
        start = time.monotonic()
        writer.write(b"ping")
        assert await reader.readexactly(4) == b"ping"
        rtt = time.monotonic() - start
        writer.close()
        await writer.wait_closed()
    assert 0.040 <= rtt <= 0.040 + 1.0  # never early; the upper bound guards against a hang


async def test_unreachable_target_closes_the_client() -> None:
    probe = await asyncio.start_server(lambda r, w: None, "127.0.0.1", 0)
    dead_port = probe.sockets[0].getsockname()[1]
    probe.close()
    await probe.wait_closed()
    async with ShapingProxy(
        target_host="127.0.0.1", target_port=dead_port, profile=TEN_MBIT_20MS, seed=0
    ) as proxy:
        reader, writer = await asyncio.open_connection("127.0.0.1", proxy.port)
        assert await asyncio.wait_for(reader.read(), 5.0) == b""
        writer.close()


async def test_exit_with_bytes_in_flight_cancels_cleanly() -> None:
    before = asyncio.all_tasks()
    async with shaped_connection(TEN_MBIT_20MS) as (_, proxy, writer):
        writer.write(bytes(500_000))
        await writer.drain()
        await asyncio.sleep(0.05)
        assert proxy.stats.uplink.bytes > 0
    await asyncio.sleep(0.05)
    assert asyncio.all_tasks() <= before | {asyncio.current_task()}
    with pytest.raises(RuntimeError, match="inside 'async with'"):
        _ = proxy.port
