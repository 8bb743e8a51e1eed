"""The field's virtual time: an event queue, and each device's two seeded link directions."""

from __future__ import annotations

import heapq
import itertools
from collections.abc import Callable

from edgeis.netem import LinkScheduler, NetworkProfile

DELIVER, SERVER, DEVICE = 0, 1, 2  # event order at one instant


class VirtualClock:
    """The event queue: callbacks at virtual times (s), run in (time, kind, schedule) order."""

    def __init__(self) -> None:
        self.now = 0.0
        self._events: list[tuple[float, int, int, Callable[[], None]]] = []
        self._seq = itertools.count()

    def at(self, t: float, kind: int, callback: Callable[[], None]) -> None:
        heapq.heappush(self._events, (t, kind, next(self._seq), callback))

    def run(self, until: float) -> None:
        """Run every event due at or before ``until`` (s)."""
        while self._events and self._events[0][0] <= until:
            t, _, _, callback = heapq.heappop(self._events)
            self.now = t
            callback()


class SimLink:
    """One device's two link directions on virtual time (seeded)."""

    def __init__(self, profile: NetworkProfile, seed: int | str) -> None:
        self.up = LinkScheduler(profile.uplink, seed=f"{seed}-up")
        self.down = LinkScheduler(profile.downlink, seed=f"{seed}-down")
        self._last = {id(self.up): 0.0, id(self.down): 0.0}

    def send(self, direction: LinkScheduler, at_s: float, size_bytes: int) -> float:
        """When ``size_bytes`` offered at ``at_s`` have all arrived, s (MTU-sized packets)."""
        at_s = max(at_s, self._last[id(direction)])  # a link takes packets in order
        self._last[id(direction)] = at_s
        mtu = direction.profile.mtu_bytes
        done = at_s
        for start in range(0, max(size_bytes, 1), mtu):
            delivered = direction.submit(at_s, min(mtu, size_bytes - start) or 1)
            done = max(done, delivered if delivered is not None else done)
        return done
