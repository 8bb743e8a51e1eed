"""The server's periodic status line: what a person watching an edge server wants to see.

Every few seconds, at INFO on the ``edgeis.status`` logger (``edgeis-server --quiet`` turns it
off; with ``--log-json`` the numbers are also fields of the JSON line)::

    edge-0: 12.4 req/s, queue 0/32, batch 1.8, clients 2, refused 0

Rates and the batch size are over the last period; queue depth and clients are as of now.
"""

from __future__ import annotations

import asyncio
import logging
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

from edgeis.protocol import StatusCode

if TYPE_CHECKING:
    from edgeis.server.service import SegmentationServer

STATUS_PERIOD_S = 5.0
status_log = logging.getLogger("edgeis.status")


@dataclass(frozen=True)
class ServerSample:
    """Cumulative counts of a server at time ``t_s`` (monotonic s)."""

    t_s: float
    requests: int  # replies sent, every method and status
    batches: int  # model calls
    batched: float  # requests in those calls
    refused: int  # RESOURCE_EXHAUSTED replies (rate limit, full queue, overload)


def take_sample(server: SegmentationServer) -> ServerSample:
    """The server's counts now."""
    return ServerSample(
        t_s=time.monotonic(),
        requests=sum(server.replies_by_status.values()),
        batches=server.metrics.batch_size.count(),
        batched=server.metrics.batch_size.total(),
        refused=server.replies_by_status[StatusCode.RESOURCE_EXHAUSTED],
    )


def status_fields(
    before: ServerSample, after: ServerSample, *, queue_depth: int, queue_capacity: int,
    clients: int,
) -> dict[str, float]:  # fmt: skip
    """The status numbers between two samples: requests/s, mean batch size (0 without a batch),
    refusals in the period, and the current queue and clients."""
    span = max(after.t_s - before.t_s, 1e-9)
    batches = after.batches - before.batches
    return {
        "requests_per_s": (after.requests - before.requests) / span,
        "queue_depth": queue_depth,
        "queue_capacity": queue_capacity,
        "batch_size": (after.batched - before.batched) / batches if batches else 0.0,
        "clients": clients,
        "refused": after.refused - before.refused,
    }


def format_status(server_id: str, fields: dict[str, float]) -> str:
    """One line: ``edge-0: 12.4 req/s, queue 0/32, batch 1.8, clients 2, refused 0`` (batch
    "-" when no batch ran in the period)."""
    batch = f"{fields['batch_size']:.1f}" if fields["batch_size"] else "-"
    return (
        f"{server_id}: {fields['requests_per_s']:.1f} req/s, "
        f"queue {fields['queue_depth']:.0f}/{fields['queue_capacity']:.0f}, "
        f"batch {batch}, clients {fields['clients']:.0f}, refused {fields['refused']:.0f}"
    )


async def log_status(server: SegmentationServer, period_s: float = STATUS_PERIOD_S) -> None:
    """Log the status line of ``server`` every ``period_s`` seconds until cancelled."""
    before = take_sample(server)
    while True:
        await asyncio.sleep(period_s)
        after = take_sample(server)
        stats = server.stats()
        fields = status_fields(
            before, after, queue_depth=stats.queue_depth, queue_capacity=stats.queue_capacity,
            clients=stats.clients,
        )  # fmt: skip
        status_log.info(format_status(server.config.server_id, fields), extra={"fields": fields})
        before = after
