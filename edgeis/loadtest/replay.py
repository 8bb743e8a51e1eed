"""``edgeis loadtest --replay``: recorded device request streams against real edge servers.

Thin replayers stand in for the devices: no camera, no tracker, many in one asyncio process,
so that a small machine can load real ``edgeis-server`` processes at the full request rate of
8 (or 64) devices. Each replaying device has its own zenoh session behind its own netem link
(``ShapingProxy``, the mix's profile, seeded by the device's number), greets the server it
chooses by liveliness and load (``ServerDirectory``, as a device does), and sends the requests
of one recorded stream (``edgeis.client.recording``) at their recorded send times divided by
``rate_scale``, each under its own client id, without waiting for earlier replies. Every reply's
status and latency is kept.

Per stage (a number of replaying devices; device ``n`` plays stream ``n`` mod the streams
given): requests sent, replies by status, latency p50/p95/p99 of the OK replies, the offered
and the answered rate, Jain's fairness of per-device answered rates, and the servers' queue
depth and batch sizes from their Stats. The knee of a ramp is the first stage whose p95 latency
is at least twice the first stage's (``KNEE_FACTOR``).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import itertools
import statistics
import time
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np

from edgeis.client.discovery import ServerDirectory
from edgeis.client.edge import EdgeError, EdgeStub
from edgeis.client.recording import RecordedRequest, RequestStream
from edgeis.evaluation.field.report import jain_index
from edgeis.netem import ShapingProxy, resolve_profile
from edgeis.protocol import ProtocolError
from edgeis.transport import AsyncZenoh, Connector, TransportError, ZenohSettings
from edgeis.transport.settings import tcp_host_port

KNEE_FACTOR = 2.0
SERVER_WAIT_S = 30.0
HELLO_TIMEOUT_S = 30.0
STATUS_NO_SERVER = "NO_SERVER"


@dataclass
class DeviceOutcome:
    """What one replaying device saw: replies by status and OK latencies, ms."""

    client_id: str
    network: str
    sent: int = 0
    statuses: Counter[str] = field(default_factory=Counter)
    latencies_ms: list[float] = field(default_factory=list)
    details: dict[str, str] = field(default_factory=dict)  # one error detail per status


class ReplayDevice:
    """One replaying device (see the module docstring); ``connector`` opens its session."""

    def __init__(
        self, *, client_id: str, network: str, seed: int, stream: RequestStream, router: str,
        request_timeout_s: float, connector: Connector = AsyncZenoh.open,
    ) -> None:  # fmt: skip
        self.client_id = client_id
        self.stream = stream
        self.request_timeout_s = request_timeout_s
        self.outcome = DeviceOutcome(client_id=client_id, network=network)
        self._profile = None if network == "none" else resolve_profile(network)
        if self._profile is not None and connector != AsyncZenoh.open:
            raise ValueError("an emulated network shapes a zenoh link: it needs a zenoh session")
        self._connector = connector
        self._seed = seed
        self._router = router

    async def run(
        self, *, ready: asyncio.Barrier, rate_scale: float, seconds: float, repeat: bool = False
    ) -> DeviceOutcome:
        """Connect and greet a server, wait at ``ready`` for the other devices, then replay
        the stream for ``seconds`` of scaled time (``repeat``: over and over, a frame interval
        between the end of one pass and the start of the next)."""
        loop = asyncio.get_running_loop()
        async with contextlib.AsyncExitStack() as stack:
            connect = self._router
            if self._profile is not None:
                host, port = tcp_host_port(self._router)
                proxy = ShapingProxy(target_host=host, target_port=port, profile=self._profile,
                                     seed=self._seed)  # fmt: skip
                await stack.enter_async_context(proxy)
                connect = f"tcp/127.0.0.1:{proxy.port}"
            transport = await self._connector(ZenohSettings.for_client(connect))
            stack.push_async_callback(transport.close)
            directory = ServerDirectory(transport, salt=self.client_id)
            stub = EdgeStub(transport, timeout_s=self.request_timeout_s)
            server_id = await directory.wait_for_server(SERVER_WAIT_S)
            if server_id is None:
                raise TimeoutError(f"{self.client_id}: no edge server came up")
            hello = dataclasses.replace(self.stream.hello, client_id=self.client_id)
            await stub.hello(server_id, hello)
            greeted = {server_id: directory.epoch(server_id)}
            await ready.wait()
            start_at = loop.time()
            tasks: set[asyncio.Task[None]] = set()
            period = self.stream.duration_s + 1.0 / self.stream.fps
            for due, record in self._schedule(rate_scale, period, repeat):
                if due >= seconds:
                    break
                await asyncio.sleep(max(0.0, start_at + due - loop.time()))
                chosen = directory.choose()
                if chosen is None:
                    self.outcome.statuses[STATUS_NO_SERVER] += 1
                    continue
                if greeted.get(chosen) != directory.epoch(chosen):
                    await stub.hello(chosen, hello)
                    greeted[chosen] = directory.epoch(chosen)
                task = asyncio.create_task(self._send(stub, chosen, record))
                tasks.add(task)
                task.add_done_callback(tasks.discard)
            if tasks:
                await asyncio.wait(tasks, timeout=self.request_timeout_s + 1.0)
            for task in tasks:
                task.cancel()
        return self.outcome

    def _schedule(
        self, rate_scale: float, period_s: float, repeat: bool
    ) -> Iterator[tuple[float, RecordedRequest]]:
        """(due s from the start, request) in order; over and over with ``repeat``."""
        for n in itertools.count() if repeat else range(1):
            for record in self.stream.requests:
                yield (n * period_s + record.send_s) / rate_scale, record

    async def _send(self, stub: EdgeStub, server_id: str, record: RecordedRequest) -> None:
        loop = asyncio.get_running_loop()
        request = dataclasses.replace(
            record.request, client_id=self.client_id, capture_time_s=time.time()
        )
        self.outcome.sent += 1
        sent = loop.time()
        try:
            await stub.infer(server_id, request)
        except EdgeError as error:
            self.outcome.statuses[error.status.name] += 1
            self.outcome.details.setdefault(error.status.name, error.detail)
            return
        except (TransportError, ProtocolError) as error:  # a time-out is RequestTimeout
            self.outcome.statuses[type(error).__name__] += 1
            return
        self.outcome.statuses["OK"] += 1
        self.outcome.latencies_ms.append((loop.time() - sent) * 1e3)


@dataclass(frozen=True, kw_only=True)
class ReplayStage:
    """One stage's results (see the module docstring)."""

    clients: int
    seconds: float
    outcomes: tuple[DeviceOutcome, ...]
    servers: tuple[dict[str, object], ...] = ()

    def to_dict(self) -> dict[str, object]:
        statuses: Counter[str] = Counter()
        latencies: list[float] = []
        for outcome in self.outcomes:
            statuses.update(outcome.statuses)
            latencies += outcome.latencies_ms
        requests = sum(o.sent for o in self.outcomes)

        def pct(q: float) -> float | None:
            return round(float(np.percentile(latencies, q)), 3) if latencies else None

        rates = [o.statuses["OK"] / self.seconds for o in self.outcomes]
        return {
            "clients": self.clients, "seconds": self.seconds, "requests": requests,
            "offered_per_s": round(requests / self.seconds, 3),
            "answered_per_s": round(statuses["OK"] / self.seconds, 3),
            "status_counts": dict(sorted(statuses.items())),
            "latency_ms_p50": pct(50), "latency_ms_p95": pct(95), "latency_ms_p99": pct(99),
            "fairness_answered": round(jain_index(rates), 4),
            "devices": [
                {"client_id": o.client_id, "network": o.network, "sent": o.sent,
                 "statuses": dict(o.statuses), "error_details": dict(o.details),
                 "latency_ms_p50": round(statistics.median(o.latencies_ms), 3)
                 if o.latencies_ms else None}
                for o in self.outcomes
            ],
            "servers": list(self.servers),
        }  # fmt: skip


def replay_knee(stages: Sequence[dict[str, object]]) -> dict[str, object] | None:
    """The first stage whose p95 latency is ``KNEE_FACTOR`` x the first stage's (None if no
    stage's is): its clients and offered rate."""
    if not stages or stages[0]["latency_ms_p95"] is None:
        return None
    base = float(stages[0]["latency_ms_p95"])
    for stage in stages[1:]:
        p95 = stage["latency_ms_p95"]
        if p95 is not None and float(p95) >= KNEE_FACTOR * base:
            return {"clients": stage["clients"], "offered_per_s": stage["offered_per_s"]}
    return None


WARM_TIMEOUT_S = 60.0
WARM_ROUNDS = 8


async def warm_up(streams: Sequence[RequestStream], router: str) -> None:
    """Send each stream's first request until every one is answered OK, so that the servers
    have opened every stream's source before a stage is measured (opening a synthetic scene
    takes seconds, and a server opens few at once: the others are refused as busy)."""
    waiting = list(streams)
    for _ in range(WARM_ROUNDS):
        firsts = [dataclasses.replace(s, requests=s.requests[:1]) for s in waiting]
        outcomes = await run_replay_stage(
            streams=firsts, clients=len(firsts), networks=["none"] * len(firsts), router=router,
            rate_scale=1.0, seconds=float("inf"), request_timeout_s=WARM_TIMEOUT_S,
            first_seed=10_000,
        )  # fmt: skip
        waiting = [s for s, o in zip(waiting, outcomes, strict=True) if o.statuses["OK"] < 1]
        if not waiting:
            return
    names = ", ".join(s.path.name for s in waiting)
    raise RuntimeError(f"the servers did not answer the first request of {names}")


async def run_replay_stage(
    *,
    streams: Sequence[RequestStream],
    clients: int,
    networks: Sequence[str],
    router: str,
    rate_scale: float,
    seconds: float,
    request_timeout_s: float,
    first_seed: int = 0,
    repeat: bool = False,
    connector: Connector = AsyncZenoh.open,
) -> tuple[DeviceOutcome, ...]:
    """Replay ``clients`` devices at once (device n: stream n mod len, ``networks[n]``), each
    with a session ``connector`` opens."""
    devices = [
        ReplayDevice(
            client_id=f"replay-{n}",
            network=networks[n],
            seed=first_seed + n,
            stream=streams[n % len(streams)],
            router=router,
            request_timeout_s=request_timeout_s,
            connector=connector,
        )
        for n in range(clients)
    ]
    ready = asyncio.Barrier(clients)  # the clock starts once every device has greeted
    async with asyncio.TaskGroup() as group:  # one device failing stops the stage
        runs = [group.create_task(d.run(ready=ready, rate_scale=rate_scale, seconds=seconds,
                                        repeat=repeat)) for d in devices]  # fmt: skip
    return tuple(run.result() for run in runs)
