"""The bounded queue and batcher, without zenoh."""

from __future__ import annotations

import asyncio
import math
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import pytest

from edgeis.server.batcher import Batcher, DeadlineExceeded, QueueFull


class Doubler:
    """Batch runner that doubles numbers, records its batches, and fails on negative items."""

    def __init__(self, delay_s: float = 0.0) -> None:
        self.batches: list[list[int]] = []
        self.threads: set[str] = set()
        self.delay_s = delay_s

    def __call__(self, items):
        self.batches.append(list(items))
        self.threads.add(threading.current_thread().name)
        time.sleep(self.delay_s)
        return [ValueError(f"negative {i}") if i < 0 else 2 * i for i in items]


@pytest.fixture
def executor():
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="model") as pool:
        yield pool


async def run_batcher(batcher):
    task = asyncio.create_task(batcher.run())
    await asyncio.sleep(0)
    return task


@pytest.mark.parametrize("max_batch", [1, 3, 4, 8])
async def test_concurrent_requests_share_model_calls(executor, max_batch):
    runner = Doubler(delay_s=0.02)
    batcher = Batcher(
        runner, executor=executor, max_batch=max_batch, max_wait_ms=20, queue_capacity=16
    )
    task = await run_batcher(batcher)
    results = await asyncio.gather(
        *(batcher.submit(i, client="dev", timeout_s=5) for i in range(8))
    )
    task.cancel()
    assert [value for value, _ in results] == [2 * i for i in range(8)]
    assert len(runner.batches) <= math.ceil(8 / max_batch)
    assert all(len(b) <= max_batch for b in runner.batches)
    assert runner.threads == {t for t in runner.threads if t.startswith("model")}
    sizes = sorted(info.batch_size for _, info in results)
    assert sizes == sorted(len(b) for b in runner.batches for _ in b)
    assert batcher.counters.batches == len(runner.batches)


async def test_full_queue_rejects_at_once(executor):
    runner = Doubler(delay_s=0.3)
    batcher = Batcher(runner, executor=executor, max_batch=1, max_wait_ms=0, queue_capacity=2)
    task = await run_batcher(batcher)
    first = asyncio.create_task(batcher.submit(1, client="dev", timeout_s=5))
    await asyncio.sleep(0.05)  # the model is busy with 1
    queued = [asyncio.create_task(batcher.submit(i, client="dev", timeout_s=5)) for i in (2, 3)]
    await asyncio.sleep(0)
    # At once: the refusal comes before the coroutine's first suspension, not after a wait.
    rejected = batcher.submit(4, client="dev", timeout_s=5)
    with pytest.raises(QueueFull, match="full"):
        rejected.send(None)
    assert [v for v, _ in await asyncio.gather(first, *queued)] == [2, 4, 6]
    assert batcher.counters.rejected == 1
    task.cancel()


async def test_expired_requests_skip_the_model(executor):
    runner = Doubler(delay_s=0.2)
    batcher = Batcher(runner, executor=executor, max_batch=1, max_wait_ms=0, queue_capacity=8)
    task = await run_batcher(batcher)
    slow = asyncio.create_task(batcher.submit(1, client="dev", timeout_s=5))
    await asyncio.sleep(0.02)
    with pytest.raises(DeadlineExceeded, match="deadline passed"):
        await batcher.submit(2, client="dev", timeout_s=0.05)
    await slow
    assert runner.batches == [[1]]  # 2 never reached the model
    assert batcher.counters.expired == 1
    task.cancel()


async def test_one_bad_item_fails_alone(executor):
    runner = Doubler()
    batcher = Batcher(runner, executor=executor, max_batch=4, max_wait_ms=20, queue_capacity=8)
    task = await run_batcher(batcher)
    results = await asyncio.gather(
        *(batcher.submit(i, client="dev", timeout_s=5) for i in (1, -1, 3)), return_exceptions=True
    )
    assert results[0][0] == 2 and results[2][0] == 6
    assert isinstance(results[1], ValueError)
    task.cancel()


async def test_batch_waits_at_most_max_wait(executor):
    runner = Doubler()
    batcher = Batcher(runner, executor=executor, max_batch=8, max_wait_ms=50, queue_capacity=8)
    task = await run_batcher(batcher)
    started = time.monotonic()
    (value, info) = await batcher.submit(5, client="dev", timeout_s=5)
    elapsed = time.monotonic() - started
    assert value == 10 and info.batch_size == 1
    assert 0.045 <= elapsed < 0.5
    task.cancel()


async def test_a_runner_returning_the_wrong_count_fails_its_batch_not_the_batcher(executor):
    calls: list[list[int]] = []

    def short_once(items):
        calls.append(list(items))
        return [] if len(calls) == 1 else [2 * i for i in items]

    batcher = Batcher(short_once, executor=executor, max_batch=4, max_wait_ms=0, queue_capacity=8)
    task = await run_batcher(batcher)
    with pytest.raises(RuntimeError, match="0 outcomes"):
        await batcher.submit(1, client="dev", timeout_s=5)
    value, _ = await batcher.submit(3, client="dev", timeout_s=5)  # the batcher still serves
    assert value == 6 and not task.done()
    task.cancel()
