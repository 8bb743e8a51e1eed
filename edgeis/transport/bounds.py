"""What a served key lets through to the event loop: the counts of queries waiting for an answer.

A queryable may be bounded (``QueryBounds``): the transport counts the queries it has handed to
the loop and not yet answered, and their payload bytes, and answers the ones beyond the bounds at
once, so a flood never queues unbounded work or memory for the loop. One ``Admission`` keeps those
counts for one queryable of any transport; the zenoh bridge calls it from zenoh's threads, so it
is thread-safe.
"""

from __future__ import annotations

import enum
import threading
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass


class Refusal(enum.Enum):
    """Why a bounded queryable answered a query in the transport."""

    TOO_LARGE = "payload over the size limit"
    OVERLOADED = "too many queries, or bytes, waiting"
    SOURCE_OVERLOADED = "too many queries of one source waiting"


@dataclass(frozen=True, kw_only=True)
class QueryBounds:
    """What a queryable lets through to the loop (see the module docstring).

    max_queries: queries handed to the loop and not yet answered. max_bytes: their payload bytes.
    max_payload_bytes: one query's payload. max_per_source: queries of one source waiting, where
    ``source_of(key)`` names a query's source (None: no per-source bound).
    refuse: ``(refusal, payload) -> reply bytes``, called in the transport (on zenoh's thread for
    the zenoh bridge) for a query refused.
    """

    max_queries: int
    max_bytes: int
    max_payload_bytes: int
    refuse: Callable[[Refusal, bytes], bytes]
    max_per_source: int | None = None
    source_of: Callable[[str], str] | None = None


def nothing() -> None:
    """The release of a query no admission counted."""
    return None


class Admission:
    """The counts a bounded queryable keeps, shared by the transport's threads and the loop's."""

    def __init__(self, bounds: QueryBounds) -> None:
        self.bounds = bounds
        self._lock = threading.Lock()
        self.queries = 0
        self.bytes = 0
        self._per_source: Counter[str] = Counter()
        self.refused: Counter[Refusal] = Counter()

    def admit(self, key: str, size: int) -> tuple[Refusal | None, Callable[[], None]]:
        """(None, release) when the query may go to the loop, (refusal, no-op) otherwise."""
        bounds = self.bounds
        source = bounds.source_of(key) if bounds.source_of is not None else ""
        with self._lock:
            refusal = None
            if size > bounds.max_payload_bytes:
                refusal = Refusal.TOO_LARGE
            elif self.queries >= bounds.max_queries or self.bytes + size > bounds.max_bytes:
                refusal = Refusal.OVERLOADED
            elif bounds.max_per_source is not None and (
                self._per_source[source] >= bounds.max_per_source
            ):
                refusal = Refusal.SOURCE_OVERLOADED
            if refusal is not None:
                self.refused[refusal] += 1
                return refusal, nothing
            self.queries += 1
            self.bytes += size
            self._per_source[source] += 1

        def release() -> None:
            with self._lock:
                self.queries -= 1
                self.bytes -= size
                self._per_source[source] -= 1
                if self._per_source[source] <= 0:
                    del self._per_source[source]

        return None, release


class BoundedQueryables:
    """The admissions of one session's bounded queryables (a base of every transport)."""

    def __init__(self) -> None:
        self._admissions: list[Admission] = []

    def _admission(self, bounds: QueryBounds | None) -> Admission | None:
        """A new queryable's admission (None: unbounded), counted by this session."""
        if bounds is None:
            return None
        admission = Admission(bounds)
        self._admissions.append(admission)
        return admission

    @property
    def waiting_queries(self) -> tuple[int, int]:
        """(queries, payload bytes) the bounded queryables have handed to the loop, unanswered."""
        return sum(a.queries for a in self._admissions), sum(a.bytes for a in self._admissions)

    def refused_queries(self) -> Counter[Refusal]:
        """Queries the bounded queryables answered in the transport, by reason."""
        total: Counter[Refusal] = Counter()
        for admission in self._admissions:
            total.update(admission.refused)
        return total
