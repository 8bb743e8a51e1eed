"""What the edge servers publish while a load test runs: their Stats, sampled over time.

The watcher is one more zenoh session on the site network (connected straight to the router,
no emulated link): it subscribes to ``edgeis/v1/stats/*`` and keeps every sample, so the test
can report queue depth over time, batch sizes and drops per server, and how the requests spread
over the servers.
"""

from __future__ import annotations

import asyncio
import logging
import statistics
from dataclasses import dataclass, field

from edgeis.protocol import STATS_PATTERN, ProtocolError, Stats, decode_stats
from edgeis.transport import AsyncZenoh, Connector, Transport, ZenohSettings

log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class ServerSummary:
    """One server over a load-test stage (counts are deltas over the stage).

    samples: Stats received; requests / errors / batches: answered Infer + Hello requests,
    non-OK replies (drops: queue full, deadline passed, rate limit...), model calls;
    mean_batch_size: requests per model call over the stage; queue_depth_mean / _max: requests
    waiting at the sampling instants; model_ms_p50: the server's median model time (last
    sample), ms; clients: clients seen in the last 30 s (last sample).
    """

    server_id: str
    samples: int
    requests: int
    errors: int
    batches: int
    mean_batch_size: float
    queue_depth_mean: float
    queue_depth_max: int
    model_ms_p50: float
    clients: int

    def to_dict(self) -> dict[str, object]:
        return dict(self.__dict__)

    @classmethod
    def silent(cls, server_id: str) -> ServerSummary:
        """A server that published nothing during the stage: no samples, nothing measured."""
        nan = float("nan")
        return cls(
            server_id=server_id, samples=0, requests=0, errors=0, batches=0,
            mean_batch_size=nan, queue_depth_mean=nan, queue_depth_max=0, model_ms_p50=nan,
            clients=0,
        )  # fmt: skip


@dataclass
class StatsLog:
    """Every Stats sample received, per server, in arrival order."""

    samples: dict[str, list[Stats]] = field(default_factory=dict)

    def add(self, stats: Stats) -> None:
        self.samples.setdefault(stats.server_id, []).append(stats)

    def summarise(self, since_s: float = 0.0) -> list[ServerSummary]:
        """One summary per server from its samples with ``time_s >= since_s`` (wall clock, s);
        deltas are taken from the last sample before ``since_s`` when there is one."""
        return [self._summary(sid, since_s) for sid in sorted(self.samples)]

    def _summary(self, server_id: str, since_s: float) -> ServerSummary:
        every = self.samples[server_id]
        before = [s for s in every if s.time_s < since_s]
        window = [s for s in every if s.time_s >= since_s]
        if not window:  # silent through the stage (stopped, or cut off): said, not hidden
            return ServerSummary.silent(server_id)
        base = before[-1] if before else None
        last = window[-1]
        requests = last.requests_total - (base.requests_total if base else 0)
        batches = last.batches_total - (base.batches_total if base else 0)
        batched = last.mean_batch_size * last.batches_total - (
            base.mean_batch_size * base.batches_total if base else 0.0
        )
        depths = [s.queue_depth for s in window]
        return ServerSummary(
            server_id=server_id,
            samples=len(window),
            requests=requests,
            errors=last.errors_total - (base.errors_total if base else 0),
            batches=batches,
            mean_batch_size=batched / batches if batches > 0 else float("nan"),
            queue_depth_mean=statistics.fmean(depths),
            queue_depth_max=max(depths),
            model_ms_p50=last.model_ms_p50,
            clients=last.clients,
        )


class StatsWatcher:
    """Subscribes to every server's Stats on the network at ``connect`` (async context), in a
    session ``connector`` opens."""

    def __init__(self, connect: str, *, connector: Connector = AsyncZenoh.open) -> None:
        self.log = StatsLog()
        self.malformed = 0  # Stats samples that did not decode
        self._settings = ZenohSettings(mode="peer", connect=(connect,), gossip_scouting=False)
        self._connector = connector
        self._transport: Transport | None = None

    async def __aenter__(self) -> StatsWatcher:
        self._transport = await self._connector(self._settings)
        self._transport.subscribe(STATS_PATTERN, self._on_stats)
        return self

    async def __aexit__(self, *exc_info: object) -> None:
        if self._transport is not None:
            await self._transport.close()

    async def wait_for(self, server_ids: set[str], timeout_s: float) -> None:
        """Return once every server in ``server_ids`` has published Stats (TimeoutError)."""
        async with asyncio.timeout(timeout_s):
            while not server_ids <= set(self.log.samples):
                await asyncio.sleep(0.1)

    def _on_stats(self, key: str, payload: bytes) -> None:
        try:
            self.log.add(decode_stats(payload))
        except ProtocolError as error:  # counted and logged; the load test goes on
            self.malformed += 1
            log.warning("malformed Stats on %s: %s", key, error)
