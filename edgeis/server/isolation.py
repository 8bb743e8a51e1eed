"""Failure isolation for batches: a batch that fails is run again one item at a time, so only the
item that fails alone gets an error and the rest of the batch is answered.

Used at two levels of the server: ``inference`` (a segmenter that rejects one frame of a batch)
and ``worker`` (any error escaping the batch runner, e.g. a decoder's ``cv2.error``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TypeVar

T = TypeVar("T")
R = TypeVar("R")


def run_isolated(
    run: Callable[[Sequence[T]], Sequence[R]],
    items: Sequence[T],
    *,
    errors: type[Exception] | tuple[type[Exception], ...],
    failed_alone: Callable[[T, Exception], R],
    batch_failed: Callable[[Exception], None] | None = None,
) -> list[R]:
    """``run(items)``, one outcome per item in order. If it raises one of ``errors``,
    ``batch_failed(error)`` is told and each item is run alone as ``run([item])``; an item whose
    own run raises one of ``errors`` gets ``failed_alone(item, error)`` as its outcome (called
    while the error is being handled, so a logger's ``exception`` sees it). Other exceptions
    propagate."""
    try:
        return list(run(items))
    except errors as error:
        if batch_failed is not None:
            batch_failed(error)
    outcomes: list[R] = []
    for item in items:
        try:
            (outcome,) = run([item])
        except errors as error:
            outcome = failed_alone(item, error)
        outcomes.append(outcome)
    return outcomes
