"""The server's queue and batching rules without I/O: which requests the model runs next.

``BatchScheduler`` is a plain object that a caller feeds with clock readings (h11's pattern):
the live server's asyncio ``Batcher`` (``edgeis.server.batcher``) drives it on the monotonic
clock, the field simulation (``edgeis.evaluation.field``) on a virtual one, so both run the same
admission, deadline and batching code.

The rules. ``offer`` queues a request with its deadline (``QueueFull`` at once when
``queue_capacity`` wait already). When the model is free and a request waits, the caller
``open``s a batch: it closes ``max_wait_ms`` later, or as soon as ``max_batch`` wait. ``take``
then hands over up to ``max_batch`` requests, chosen by the scheduler's ``order``, and those whose
deadline has passed (expired: they skip the model).

Orders:

* ``arrival``: first come, first served.
* ``need``: the requests of the clients whose newest result is oldest first (the server's own
  record of when it last answered each client; a client never answered comes first), ties in
  arrival order. With devices sharing one edge, a device whose masks are fresh waits behind one
  whose masks are stale, whatever order their frames arrived in.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Generic, TypeVar

T = TypeVar("T")

ORDERS: tuple[str, ...] = ("arrival", "need")
MAX_TRACKED_CLIENTS = 4096  # clients whose last answer the ``need`` order remembers


class QueueFull(Exception):
    """The request queue is at capacity."""


@dataclass(eq=False)
class Ticket(Generic[T]):
    """A queued request: its item, the client it serves, when it was queued and its deadline
    (s, the caller's clock)."""

    item: T
    client: str
    enqueued: float
    deadline: float
    seq: int = field(default=0)


@dataclass
class SchedulerCounters:
    """Totals since start: batches taken, requests in them, expired, rejected (queue full)."""

    batches: int = 0
    batched_requests: int = 0
    expired: int = 0
    rejected: int = 0

    @property
    def mean_batch_size(self) -> float:
        return self.batched_requests / self.batches if self.batches else 0.0


class BatchScheduler(Generic[T]):
    """The bounded queue and batch rules (see the module docstring)."""

    def __init__(
        self, *, max_batch: int, max_wait_ms: float, queue_capacity: int, order: str = "arrival"
    ) -> None:
        if max_batch < 1 or queue_capacity < 1 or max_wait_ms < 0:
            raise ValueError("max_batch and queue_capacity must be >= 1, max_wait_ms >= 0")
        if order not in ORDERS:
            raise ValueError(f"unknown scheduling order {order!r}; known: {ORDERS}")
        self.max_batch = max_batch
        self.max_wait_s = max_wait_ms / 1e3
        self.queue_capacity = queue_capacity
        self.order = order
        self.counters = SchedulerCounters()
        self._waiting: list[Ticket[T]] = []
        self._opened_at: float | None = None
        self._seq = 0
        self._answered_at: dict[str, float] = {}  # client -> when its last result was taken

    def __len__(self) -> int:
        """Requests waiting (not yet taken)."""
        return len(self._waiting)

    @property
    def is_open(self) -> bool:
        """Whether a batch is being gathered."""
        return self._opened_at is not None

    def offer(self, item: T, *, client: str, now: float, timeout_s: float) -> Ticket[T]:
        """Queue ``item`` for ``client``, due ``timeout_s`` after ``now``; QueueFull at once when
        ``queue_capacity`` requests wait."""
        if len(self._waiting) >= self.queue_capacity:
            self.counters.rejected += 1
            raise QueueFull(f"request queue is full ({self.queue_capacity} waiting)")
        self._seq += 1
        ticket = Ticket(item=item, client=client, enqueued=now, deadline=now + timeout_s,
                        seq=self._seq)  # fmt: skip
        self._waiting.append(ticket)
        return ticket

    def withdraw(self, ticket: Ticket[T]) -> bool:
        """Remove a request its caller gave up on; whether it was still waiting."""
        try:
            self._waiting.remove(ticket)
        except ValueError:
            return False
        return True

    def open(self, now: float) -> None:
        """The model is free and a request waits: start gathering a batch (no-op when one is
        being gathered or nothing waits)."""
        if self._opened_at is None and self._waiting:
            self._opened_at = now

    def closes_at(self) -> float | None:
        """When the open batch is due to be taken (None: none is open); at once when full."""
        if self._opened_at is None:
            return None
        if len(self._waiting) >= self.max_batch:
            return self._opened_at
        return self._opened_at + self.max_wait_s

    def take(self, now: float) -> tuple[list[Ticket[T]], list[Ticket[T]]]:
        """Close the open batch: up to ``max_batch`` requests in the scheduler's order, split
        into those to run and those whose deadline has passed by ``now``."""
        self._opened_at = None
        chosen = sorted(self._waiting, key=self.rank)[: self.max_batch]
        taken = set(map(id, chosen))
        self._waiting = [t for t in self._waiting if id(t) not in taken]
        live = [t for t in chosen if now < t.deadline]
        expired = [t for t in chosen if now >= t.deadline]
        self.counters.expired += len(expired)
        if live:
            self.counters.batches += 1
            self.counters.batched_requests += len(live)
        for ticket in live:
            self._answered_at[ticket.client] = now
        if len(self._answered_at) > MAX_TRACKED_CLIENTS:  # forget the longest-served first
            for client, _ in sorted(self._answered_at.items(), key=lambda kv: kv[1])[
                : len(self._answered_at) - MAX_TRACKED_CLIENTS
            ]:
                del self._answered_at[client]
        return live, expired

    def rank(self, ticket: Ticket[T]) -> tuple[float, int]:
        """The sort key of a waiting ticket under the scheduler's order (lowest runs first).
        An evaluation that knows more than a server can (``edgeis.evaluation.field``'s
        ``oracle`` order) ranks by overriding it."""
        if self.order == "need":
            return (self._answered_at.get(ticket.client, float("-inf")), ticket.seq)
        return (0.0, ticket.seq)
