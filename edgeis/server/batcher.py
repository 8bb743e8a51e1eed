"""Bounded request queue and cross-client batcher in front of one model worker thread.

``submit`` enqueues a request (``QueueFull`` at once when the queue is at capacity) and awaits
its result. The batcher takes the first waiting request, then gathers more until ``max_batch``
are taken or ``max_wait_ms`` has passed since it took the first, drops those whose deadline has
passed (``DeadlineExceeded``, without running the model) and runs the rest as one batch in the
worker thread, so the event loop never blocks on the model.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass
from typing import Generic, TypeVar

log = logging.getLogger(__name__)

T = TypeVar("T")
R = TypeVar("R")

# One outcome per batch item, in order: its result, or the exception that item alone raised.
BatchRunner = Callable[[Sequence[T]], Sequence["R | Exception"]]


class QueueFull(Exception):
    """The request queue is at capacity."""


class DeadlineExceeded(Exception):
    """A request's deadline passed before the model reached it."""


@dataclass(frozen=True)
class BatchInfo:
    """How a request was served: time spent queued (ms) and the size of its batch."""

    queued_ms: float
    batch_size: int


@dataclass(eq=False)
class _Job(Generic[T, R]):
    item: T
    deadline: float  # time.monotonic() seconds
    enqueued: float
    future: asyncio.Future[tuple[R, BatchInfo]]


@dataclass
class BatcherCounters:
    """Totals since start: batches run, requests served in them, expired, rejected."""

    batches: int = 0
    batched_requests: int = 0
    expired: int = 0
    rejected: int = 0

    @property
    def mean_batch_size(self) -> float:
        return self.batched_requests / self.batches if self.batches else 0.0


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
    ) -> None:
        if max_batch < 1 or queue_capacity < 1 or max_wait_ms < 0:
            raise ValueError("max_batch and queue_capacity must be >= 1, max_wait_ms >= 0")
        self._run_batch = run_batch
        self._executor = executor
        self._max_batch = max_batch
        self._max_wait_s = max_wait_ms / 1e3
        self._queue: asyncio.Queue[_Job[T, R]] = asyncio.Queue(maxsize=queue_capacity)
        self.counters = BatcherCounters()
        self.in_flight = 0

    @property
    def queue_depth(self) -> int:
        return self._queue.qsize()

    @property
    def queue_capacity(self) -> int:
        return self._queue.maxsize

    async def submit(self, item: T, *, timeout_s: float) -> tuple[R, BatchInfo]:
        """Queue ``item`` and await its result; its deadline is ``timeout_s`` from now.

        Raises QueueFull (at once), DeadlineExceeded, or the exception ``run_batch`` gave for it.
        """
        now = time.monotonic()
        job = _Job(item, now + timeout_s, now, asyncio.get_running_loop().create_future())
        try:
            self._queue.put_nowait(job)
        except asyncio.QueueFull:
            self.counters.rejected += 1
            raise QueueFull(f"request queue is full ({self._queue.maxsize} waiting)") from None
        return await job.future

    async def run(self) -> None:
        """Serve batches until cancelled; queued requests then fail with CancelledError."""
        try:
            while True:
                batch = await self._gather()
                live = self._drop_expired(batch)
                if live:
                    await self._run(live)
        finally:
            self._fail_waiting()

    async def _gather(self) -> list[_Job[T, R]]:
        batch = [await self._queue.get()]
        closes_at = time.monotonic() + self._max_wait_s
        while len(batch) < self._max_batch:
            remaining = closes_at - time.monotonic()
            if remaining <= 0:
                break
            try:
                batch.append(await asyncio.wait_for(self._queue.get(), remaining))
            except TimeoutError:
                break
        while len(batch) < self._max_batch and not self._queue.empty():
            batch.append(self._queue.get_nowait())
        return batch

    def _drop_expired(self, batch: list[_Job[T, R]]) -> list[_Job[T, R]]:
        now = time.monotonic()
        live = []
        for job in batch:
            if job.future.done():  # the requester gave up (cancelled)
                continue
            if now >= job.deadline:
                self.counters.expired += 1
                late_ms = (now - job.deadline) * 1e3
                job.future.set_exception(
                    DeadlineExceeded(f"deadline passed {late_ms:.1f} ms before the model was free")
                )
            else:
                live.append(job)
        return live

    async def _run(self, live: list[_Job[T, R]]) -> None:
        started = time.monotonic()
        self.in_flight = len(live)
        try:
            outcomes = await asyncio.get_running_loop().run_in_executor(
                self._executor, self._run_batch, [job.item for job in live]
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
        self.counters.batches += 1
        self.counters.batched_requests += len(live)
        for job, outcome in zip(live, outcomes, strict=True):
            if job.future.done():
                continue
            if isinstance(outcome, Exception):
                job.future.set_exception(outcome)
            else:
                info = BatchInfo(queued_ms=(started - job.enqueued) * 1e3, batch_size=len(live))
                job.future.set_result((outcome, info))

    def _fail_waiting(self) -> None:
        while not self._queue.empty():
            job = self._queue.get_nowait()
            if not job.future.done():
                job.future.cancel()
