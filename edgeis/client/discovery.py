"""Which edge servers are up, and how loaded: liveliness tokens plus the Stats they publish.

zenoh does not spread queries across several queryables by itself (a plain get reaches all of
them; a "complete" one wins), so each client picks one server explicitly and addresses it by id
in the key. Load is (queue depth + in-flight) / queue capacity from the server's latest Stats;
servers without Stats yet count as idle. Among the live servers whose load is within
``LOAD_TOLERANCE`` of the lowest, the client takes the one that ranks first for it by
rendezvous (highest-random-weight) hashing of (its zenoh session id, server id): devices that
start together spread evenly over idle servers instead of all taking the smallest id, each
device keeps to the same server while loads are even (its cached state there stays useful),
and only the devices that ranked an overloaded server first move off it.
"""

from __future__ import annotations

import asyncio
import hashlib
import logging
from collections.abc import Mapping

from edgeis.protocol import (
    LIVELINESS_PATTERN,
    STATS_PATTERN,
    ProtocolError,
    Stats,
    decode_stats,
    server_id_from_liveliness_key,
)
from edgeis.transport import Transport

log = logging.getLogger(__name__)

LOAD_TOLERANCE = 0.125
"""Loads (share of queue capacity) this close to the lowest count as equal: 4 of 32 slots."""


def rendezvous_weight(salt: str, server_id: str) -> int:
    """The rank of ``server_id`` for the client ``salt`` (higher first); stable across runs."""
    digest = hashlib.blake2b(f"{salt}/{server_id}".encode(), digest_size=8).digest()
    return int.from_bytes(digest, "big")


def choose_server(
    loads: Mapping[str, float], salt: str, *, tolerance: float = LOAD_TOLERANCE
) -> str | None:
    """The server a client ``salt`` should use, given each live server's load (0..1+).

    Among the servers within ``tolerance`` of the lowest load, the one with the highest
    rendezvous weight for ``salt``; None when ``loads`` is empty.
    """
    if not loads:
        return None
    lowest = min(loads.values())
    near = [sid for sid, load in loads.items() if load <= lowest + tolerance]
    return max(near, key=lambda sid: (rendezvous_weight(salt, sid), sid))


class ServerDirectory:
    """Live edge servers and their load, kept current from the transport on the event loop."""

    def __init__(self, transport: Transport, *, salt: str | None = None) -> None:
        """``salt``: what ranks the servers for this client (default: its session id)."""
        self._salt = transport.session_id if salt is None else salt
        self._alive: set[str] = set()
        self._epochs: dict[str, int] = {}
        self._stats: dict[str, Stats] = {}
        self._changed = asyncio.Event()
        transport.watch_liveliness(LIVELINESS_PATTERN, self._on_liveliness)
        transport.subscribe(STATS_PATTERN, self._on_stats)

    @property
    def alive(self) -> frozenset[str]:
        return frozenset(self._alive)

    def epoch(self, server_id: str) -> int:
        """How many times ``server_id`` has come up; it changes when the server restarts."""
        return self._epochs.get(server_id, 0)

    def stats(self, server_id: str) -> Stats | None:
        """The latest Stats of ``server_id``, or None."""
        return self._stats.get(server_id)

    def choose(self) -> str | None:
        """The live server to use (see ``choose_server``), or None when none is alive."""
        return choose_server({sid: self._load(sid) for sid in self._alive}, self._salt)

    def _load(self, server_id: str) -> float:
        stats = self._stats.get(server_id)
        if stats is None or stats.queue_capacity == 0:
            return 0.0
        return (stats.queue_depth + stats.in_flight) / stats.queue_capacity

    async def wait_for_server(self, timeout_s: float) -> str | None:
        """A live server as soon as there is one, or None after ``timeout_s``."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while (chosen := self.choose()) is None:
            remaining = deadline - loop.time()
            if remaining <= 0:
                return None
            self._changed.clear()
            try:
                await asyncio.wait_for(self._changed.wait(), remaining)
            except TimeoutError:
                return None
        return chosen

    def _on_liveliness(self, key: str, alive: bool) -> None:
        try:
            server_id = server_id_from_liveliness_key(key)
        except ProtocolError as error:
            log.warning("ignoring liveliness token %s: %s", key, error)
            return
        if alive:
            if server_id not in self._alive:
                self._epochs[server_id] = self._epochs.get(server_id, 0) + 1
            self._alive.add(server_id)
        else:
            self._alive.discard(server_id)
            self._stats.pop(server_id, None)
        log.info("server %s is %s", server_id, "up" if alive else "gone")
        self._changed.set()

    def _on_stats(self, key: str, payload: bytes) -> None:
        try:
            stats = decode_stats(payload)
        except ProtocolError as error:
            log.warning("ignoring stats on %s: %s", key, error)
            return
        self._stats[stats.server_id] = stats
