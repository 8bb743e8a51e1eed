"""Per-stage wall time of the VO mask tracker, for the benchmark's breakdown."""

from __future__ import annotations

import time
from collections import defaultdict
from collections.abc import Iterator
from contextlib import contextmanager


class StageClock:
    """Milliseconds spent per named stage since the last ``take`` (stages may nest: a nested
    stage's time counts in both)."""

    def __init__(self) -> None:
        self._ms: defaultdict[str, float] = defaultdict(float)

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        """Time the ``with`` block under ``name``."""
        started = time.perf_counter()
        try:
            yield
        finally:
            self._ms[name] += (time.perf_counter() - started) * 1e3

    def take(self) -> dict[str, float]:
        """The stage times (ms) gathered so far, and start over."""
        out = dict(self._ms)
        self._ms.clear()
        return out
