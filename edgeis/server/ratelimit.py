"""Per-client rate limiting: one token bucket per client id, in bounded memory.

Each client may make ``rate_per_s`` requests a second on average and ``burst`` at once. Buckets
live in an LRU map of at most ``max_clients`` entries; a client pushed out starts again with a full
bucket. The key is whatever identifies a client to the caller: the server uses the request's
identity (``edgeis.server.admission``: the client id of a v2 request key, which the zenoh ACL can
bind to the device's authenticated name). A request may cost more than one token
(``allow(client, cost)``: the decode budget counts pixels).
"""

from __future__ import annotations

import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass


@dataclass
class _Bucket:
    tokens: float
    updated_s: float


class RateLimiter:
    """Token buckets keyed by client id; ``allow(client)`` spends one token if there is one.

    rate_per_s: tokens added per second (> 0). burst: bucket size, tokens (>= 1).
    max_clients: buckets kept (least recently used ones are dropped). clock: seconds, monotonic.
    """

    def __init__(
        self,
        *,
        rate_per_s: float,
        burst: float,
        max_clients: int = 4096,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if rate_per_s <= 0 or burst < 1 or max_clients < 1:
            raise ValueError("rate_per_s must be > 0, burst >= 1 and max_clients >= 1")
        self.rate_per_s = rate_per_s
        self.burst = burst
        self._max_clients = max_clients
        self._clock = clock
        self._buckets: OrderedDict[str, _Bucket] = OrderedDict()

    def __len__(self) -> int:
        return len(self._buckets)

    def allow(self, client: str, cost: float = 1.0) -> bool:
        """Whether ``client`` may spend ``cost`` tokens now (spending them if so)."""
        now = self._clock()
        bucket = self._buckets.get(client)
        if bucket is None:
            bucket = _Bucket(self.burst, now)
            self._buckets[client] = bucket
            if len(self._buckets) > self._max_clients:
                self._buckets.popitem(last=False)
        else:
            self._buckets.move_to_end(client)
            elapsed = max(0.0, now - bucket.updated_s)
            bucket.tokens = min(self.burst, bucket.tokens + elapsed * self.rate_per_s)
            bucket.updated_s = now
        if bucket.tokens >= cost:
            bucket.tokens -= cost
            return True
        return False

    def retry_after_s(self, client: str) -> float:
        """Seconds until ``client`` has a token again (0.0 if it has one or is unknown)."""
        bucket = self._buckets.get(client)
        if bucket is None or bucket.tokens >= 1.0:
            return 0.0
        return (1.0 - bucket.tokens) / self.rate_per_s
