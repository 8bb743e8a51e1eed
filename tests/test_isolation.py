"""Failure isolation: a failing batch is rerun item by item, and only the bad item fails."""

from __future__ import annotations

import pytest

from edgeis.server.isolation import run_isolated


def doubling_unless_negative(calls: list[list[int]]):
    def run(items):
        calls.append(list(items))
        if any(i < 0 for i in items):
            raise ValueError(f"negative in {list(items)}")
        return [2 * i for i in items]

    return run


def test_a_good_batch_runs_once():
    calls: list[list[int]] = []
    out = run_isolated(
        doubling_unless_negative(calls), [1, 2, 3], errors=ValueError,
        failed_alone=lambda item, error: None,
    )  # fmt: skip
    assert out == [2, 4, 6] and calls == [[1, 2, 3]]


def test_a_bad_item_fails_alone_and_the_rest_are_answered():
    calls: list[list[int]] = []
    told: list[str] = []
    out = run_isolated(
        doubling_unless_negative(calls), [1, -5, 3], errors=ValueError,
        failed_alone=lambda item, error: f"item {item}: {error}",
        batch_failed=lambda error: told.append(str(error)),
    )  # fmt: skip
    assert out == [2, "item -5: negative in [-5]", 6]
    assert calls == [[1, -5, 3], [1], [-5], [3]]
    assert told == ["negative in [1, -5, 3]"]


def test_errors_not_named_propagate():
    def run(items):
        raise KeyError("not isolated")

    with pytest.raises(KeyError):
        run_isolated(run, [1], errors=ValueError, failed_alone=lambda item, error: None)


def test_a_runner_giving_the_wrong_count_for_one_item_fails_that_item():
    def run(items):
        if len(items) > 1:
            raise ValueError("batch")
        return [] if items[0] == 0 else [items[0]]

    out = run_isolated(run, [0, 7], errors=ValueError, failed_alone=lambda item, error: "failed")
    assert out == ["failed", 7]
