"""The live server's batcher: the scheduling rules on the monotonic clock, the model in a thread.

``submit`` queues a request (``QueueFull`` at once when the queue is at capacity) and awaits
its result. The rules of which requests run together and when are ``BatchScheduler``'s
(``edgeis.server.scheduling``: gather until ``max_batch`` or ``max_wait_ms`` after the model
became free, drop the expired without running the model, choose by ``order``); this module
drives them on ``time.monotonic`` and runs each batch in the worker thread, so the event loop
never blocks on the model.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass
from typing import Generic, TypeVar

from edgeis.server.scheduling import BatchScheduler, QueueFull, SchedulerCounters, Ticket

log = logging.getLogger(__name__)

T = TypeVar("T")
R = TypeVar("R")

__all__ = ["BatchInfo", "BatchRunner", "Batcher", "DeadlineExceeded", "QueueFull"]

# One outcome per batch item, in order: its result, or the exception that item alone raised.
BatchRunner = Callable[[Sequence[T]], Sequence["R | Exception"]]


class DeadlineExceeded(Exception):
    """A request's deadline passed before the model reached it."""


@dataclass(frozen=True)
class BatchInfo:
    """How a request was served: time spent queued (ms) and the size of its batch."""

    queued_ms: float
    batch_size: int


class Batcher(Generic[T, R]):
    """Runs ``run_batch`` over batches of submitted items in ``executor`` (one worker thread)."""

    def __init__(
        self,
        run_batch: BatchRunner,
        *,
        executor: Executor,
        max_batch: int,
        max_wait_ms: float,
        queue_capacity: int,
        order: str = "arrival",
    ) -> None:
        self._run_batch = run_batch
        self._executor = executor
        self.scheduler: BatchScheduler[T] = BatchScheduler(
            max_batch=max_batch, max_wait_ms=max_wait_ms, queue_capacity=queue_capacity,
            order=order,
        )  # fmt: skip
        self._futures: dict[int, asyncio.Future[tuple[R, BatchInfo]]] = {}  # by id(ticket)
        self._arrived = asyncio.Event()
        self.in_flight = 0

    @property
    def counters(self) -> SchedulerCounters:
        return self.scheduler.counters

    @property
    def queue_depth(self) -> int:
        return len(self.scheduler)

    @property
    def queue_capacity(self) -> int:
        return self.scheduler.queue_capacity

    async def submit(self, item: T, *, client: str, timeout_s: float) -> tuple[R, BatchInfo]:
        """Queue ``item`` of ``client`` (the identity it is charged to, which the ``need`` order
        ranks by) and await its result; its deadline is ``timeout_s`` from now.

        Raises QueueFull (at once), DeadlineExceeded, or the exception ``run_batch`` gave for it.
        """
        ticket = self.scheduler.offer(
            item, client=client, now=time.monotonic(), timeout_s=timeout_s
        )
        future: asyncio.Future[tuple[R, BatchInfo]] = asyncio.get_running_loop().create_future()
        self._futures[id(ticket)] = future
        self._arrived.set()
        try:
            return await future
        finally:
            if self.scheduler.withdraw(ticket):  # the caller gave up while it waited
                self._futures.pop(id(ticket), None)

    async def run(self) -> None:
        """Serve batches until cancelled; queued requests then fail with CancelledError."""
        try:
            while True:
                live = await self._gather()
                if live:
                    await self._run(live)
        finally:
            self._fail_waiting()

    async def _gather(self) -> list[tuple[Ticket[T], asyncio.Future[tuple[R, BatchInfo]]]]:
        """Wait for a request, gather a batch by the scheduler's rules, fail the expired."""
        scheduler = self.scheduler
        while not len(scheduler):
            self._arrived.clear()
            await self._arrived.wait()
        scheduler.open(time.monotonic())
        while (closes_at := scheduler.closes_at()) is not None and (
            remaining := closes_at - time.monotonic()
        ) > 0:
            self._arrived.clear()
            try:
                await asyncio.wait_for(self._arrived.wait(), remaining)
            except TimeoutError:
                break
        now = time.monotonic()
        live, expired = scheduler.take(now)
        for ticket in expired:
            future = self._futures.pop(id(ticket))
            if not future.done():
                late_ms = (now - ticket.deadline) * 1e3
                future.set_exception(
                    DeadlineExceeded(f"deadline passed {late_ms:.1f} ms before the model was free")
                )
        taken = [(ticket, self._futures.pop(id(ticket))) for ticket in live]
        return [(ticket, future) for ticket, future in taken if not future.done()]

    async def _run(self, live: list[tuple[Ticket[T], asyncio.Future[tuple[R, BatchInfo]]]]) -> None:
        started = time.monotonic()
        self.in_flight = len(live)
        try:
            outcomes = await asyncio.get_running_loop().run_in_executor(
                self._executor, self._run_batch, [ticket.item for ticket, _ in live]
            )
        except Exception as error:  # the whole batch failed: every request in it learns why
            log.exception("batch of %d failed", len(live))
            outcomes = [error] * len(live)
        finally:
            self.in_flight = 0
        if len(outcomes) != len(live):  # a broken runner fails its batch, not the batcher
            log.error("run_batch returned %d outcomes for %d items", len(outcomes), len(live))
            error = RuntimeError(f"run_batch returned {len(outcomes)} outcomes for {len(live)}")
            outcomes = [error] * len(live)
        for (ticket, future), outcome in zip(live, outcomes, strict=True):
            if future.done():
                continue
            if isinstance(outcome, Exception):
                future.set_exception(outcome)
            else:
                info = BatchInfo(queued_ms=(started - ticket.enqueued) * 1e3, batch_size=len(live))
                future.set_result((outcome, info))

    def _fail_waiting(self) -> None:
        for future in self._futures.values():
            if not future.done():
                future.cancel()
        self._futures.clear()
