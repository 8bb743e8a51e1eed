"""The server's scheduling rules without I/O: capacity, batching window, deadlines, order."""

from __future__ import annotations

import pytest

from edgeis.server.scheduling import BatchScheduler, QueueFull


def _scheduler(**kw) -> BatchScheduler[str]:
    args = {"max_batch": 2, "max_wait_ms": 10.0, "queue_capacity": 3, "order": "arrival"} | kw
    return BatchScheduler(**args)


def test_a_full_queue_refuses_at_once_and_counts_it():
    s = _scheduler()
    for n in range(3):
        s.offer(f"r{n}", client="a", now=0.0, timeout_s=1.0)
    with pytest.raises(QueueFull, match="3 waiting"):
        s.offer("r3", client="a", now=0.0, timeout_s=1.0)
    assert s.counters.rejected == 1 and len(s) == 3


def test_a_batch_closes_after_max_wait_or_at_once_when_full():
    s = _scheduler()
    assert s.closes_at() is None
    s.offer("a", client="a", now=1.0, timeout_s=1.0)
    s.open(1.0)
    assert s.closes_at() == pytest.approx(1.010)
    s.open(1.005)  # already open: the window keeps its start
    assert s.closes_at() == pytest.approx(1.010)
    s.offer("b", client="b", now=1.002, timeout_s=1.0)
    assert s.closes_at() == pytest.approx(1.0)  # max_batch waiting: due at once
    live, expired = s.take(1.003)
    assert [t.item for t in live] == ["a", "b"] and not expired and not s.is_open
    assert s.counters.batches == 1 and s.counters.batched_requests == 2


def test_expired_requests_are_taken_but_not_run():
    s = _scheduler()
    s.offer("late", client="a", now=0.0, timeout_s=0.5)
    s.offer("fine", client="b", now=0.4, timeout_s=0.5)
    s.open(0.6)
    live, expired = s.take(0.6)
    assert [t.item for t in live] == ["fine"] and [t.item for t in expired] == ["late"]
    assert s.counters.expired == 1 and s.counters.batched_requests == 1


def test_need_order_serves_the_client_answered_longest_ago_first():
    s = _scheduler(max_batch=1, queue_capacity=8, order="need")
    s.offer("a1", client="a", now=0.0, timeout_s=9.0)
    s.open(0.0)
    assert [t.item for t in s.take(0.0)[0]] == ["a1"]  # a was served at t = 0
    s.offer("b1", client="b", now=0.5, timeout_s=9.0)
    s.offer("a2", client="a", now=0.1, timeout_s=9.0)  # earlier arrival, fresher client
    s.offer("c1", client="c", now=0.6, timeout_s=9.0)
    order = []
    for now in (1.0, 2.0, 3.0):
        s.open(now)
        order += [t.item for t in s.take(now)[0]]
    assert order == ["b1", "c1", "a2"]  # never-answered clients first, in arrival order
    fifo = _scheduler(max_batch=3, queue_capacity=8, order="arrival")
    for item, at in (("x", 0.2), ("y", 0.1)):
        fifo.offer(item, client=item, now=at, timeout_s=9.0)
    fifo.open(1.0)
    assert [t.item for t in fifo.take(1.0)[0]] == ["x", "y"]  # the order offered


def test_a_withdrawn_request_leaves_the_queue():
    s = _scheduler()
    ticket = s.offer("gone", client="a", now=0.0, timeout_s=1.0)
    assert s.withdraw(ticket) and len(s) == 0 and not s.withdraw(ticket)


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="max_batch"):
        _scheduler(max_batch=0)
    with pytest.raises(ValueError, match="unknown scheduling order 'lifo'"):
        _scheduler(order="lifo")
