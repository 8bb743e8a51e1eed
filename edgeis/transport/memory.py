"""An in-process network of transport sessions on one event loop: the ``Transport`` for tests.

``MemoryNetwork`` stands for one connected zenoh network (a router and its peers); each ``open``
joins a ``MemoryTransport`` session to it. A session sees what zenoh sessions see of each other,
and in the same order of events, only without sockets and threads:

* a query goes to the first live queryable whose key expression intersects its key (queryables are
  complete, as the zenoh bridge declares them, so one answers); with none it ends in
  ``NoResponder``, and when the serving session closes before answering, too; past ``timeout_s``
  it raises ``RequestTimeout``; only the first reply counts;
* a query or reply larger than the receiving session's ``max_message_bytes`` is dropped unseen,
  so its querier times out (zenoh's limit, applied to the payload alone and every time);
* bounded queryables admit queries with the same ``bounds.Admission`` as the bridge;
* samples reach every matching subscriber, the publisher's own included; a liveliness watcher
  hears the tokens alive when it starts, then every declaration and withdrawal.

Handlers and callbacks run on the loop in a later turn than the call that caused them
(``loop.call_soon``), never inside it, as zenoh's callbacks reach the loop.
"""

from __future__ import annotations

import asyncio
import itertools
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from edgeis.transport.bounds import Admission, BoundedQueryables, QueryBounds, nothing
from edgeis.transport.errors import NoResponder, RequestTimeout, TransportError
from edgeis.transport.interface import IncomingQuery
from edgeis.transport.settings import ZenohSettings


def _chunks(key_expr: str) -> tuple[str, ...]:
    """The chunks of a key expression; ValueError for one zenoh would not accept."""
    chunks = tuple(key_expr.split("/"))
    if not key_expr or any(not c or ("*" in c and c not in ("*", "**")) for c in chunks):
        raise ValueError(f"invalid key expression {key_expr!r}")
    return chunks


def intersects(a: str, b: str) -> bool:
    """Whether key expressions ``a`` and ``b`` share a key (``*``: one chunk, ``**``: any)."""
    left, right = _chunks(a), _chunks(b)
    seen: dict[tuple[int, int], bool] = {}

    def meet(i: int, j: int) -> bool:
        if (i, j) not in seen:
            if i == len(left) or j == len(right):
                rest = left[i:] or right[j:]
                seen[i, j] = all(c == "**" for c in rest)
            elif left[i] == "**":
                seen[i, j] = meet(i + 1, j) or meet(i, j + 1)
            elif right[j] == "**":
                seen[i, j] = meet(i, j + 1) or meet(i + 1, j)
            else:
                same = left[i] == right[j] or "*" in (left[i], right[j])
                seen[i, j] = same and meet(i + 1, j + 1)
        return seen[i, j]

    return meet(0, 0)


@dataclass(eq=False)
class MemoryQuery:
    """A query delivered to a served key (an ``interface.IncomingQuery``)."""

    key: str
    payload: bytes
    _send: Callable[[bytes], None] = field(repr=False)
    _release: Callable[[], None] = field(default=nothing, repr=False)
    _answered: bool = field(default=False, repr=False)

    def reply(self, payload: bytes) -> None:
        """Send ``payload`` as the reply and finish the query (once; later calls are ignored)."""
        if self._answered:
            return
        self._answered = True
        try:
            self._send(bytes(payload))
        finally:
            self._release()


@dataclass(eq=False)
class _Queryable:
    owner: MemoryTransport
    key_expr: str
    handler: Callable[[IncomingQuery], None]
    admission: Admission | None
    open_queries: set[asyncio.Future[bytes]] = field(default_factory=set)


@dataclass(eq=False)
class _Watcher:
    owner: MemoryTransport
    key_expr: str
    handler: Callable[..., None]


class MemoryNetwork:
    """Sessions of one process that reach each other (see the module docstring)."""

    def __init__(self) -> None:
        self._ids = itertools.count(1)
        self._loop: asyncio.AbstractEventLoop | None = None
        self.queryables: list[_Queryable] = []
        self.subscribers: list[_Watcher] = []
        self.watchers: list[_Watcher] = []
        self.tokens: Counter[str] = Counter()

    async def open(self, settings: ZenohSettings | None = None) -> MemoryTransport:
        """Join a new session; of ``settings`` only ``max_message_bytes`` applies (a
        ``Connector``, like ``AsyncZenoh.open``)."""
        loop = asyncio.get_running_loop()
        if self._loop is not None and self._loop is not loop and not self._loop.is_closed():
            raise RuntimeError("every session of a MemoryNetwork must run on one event loop")
        self._loop = loop
        limit = settings.max_message_bytes if settings is not None else None
        return MemoryTransport(self, loop, f"mem{next(self._ids)}", max_message_bytes=limit)

    def post(self, callback: Callable[..., Any], *args: Any) -> None:
        """Run ``callback(*args)`` in a later turn of the network's loop."""
        assert self._loop is not None
        self._loop.call_soon(callback, *args)

    def _liveliness(self, key: str, alive: bool) -> None:
        for watcher in list(self.watchers):
            if intersects(watcher.key_expr, key):
                self.post(watcher.handler, key, alive)


class MemoryTransport(BoundedQueryables):
    """One session of a ``MemoryNetwork`` (a ``Transport``). Open with ``await network.open()``."""

    def __init__(
        self,
        network: MemoryNetwork,
        loop: asyncio.AbstractEventLoop,
        session_id: str,
        *,
        max_message_bytes: int | None = None,
    ) -> None:
        super().__init__()
        self._network = network
        self._loop = loop
        self._id = session_id
        self.max_message_bytes = max_message_bytes
        self._closed = False
        self._queryables: list[_Queryable] = []
        self._watchers: list[_Watcher] = []
        self._tokens: list[str] = []

    async def __aenter__(self) -> MemoryTransport:
        return self

    async def __aexit__(self, *exc_info: object) -> None:
        await self.close()

    @property
    def session_id(self) -> str:
        """This session's id on its network."""
        return self._id

    async def close(self) -> None:
        """Withdraw this session's tokens, subscribers and queryables; the queries its
        queryables have not answered end in NoResponder, as zenoh's do."""
        if self._closed:
            return
        self._closed = True
        network = self._network
        for token in list(self._tokens):
            self._withdraw(token)
        for watcher in self._watchers:
            for registry in (network.subscribers, network.watchers):
                if watcher in registry:
                    registry.remove(watcher)
        for queryable in self._queryables:
            network.queryables.remove(queryable)
            for future in list(queryable.open_queries):
                network.post(_settle, future, NoResponder("the serving session closed"))
        self._queryables.clear()
        await asyncio.sleep(0)  # as zenoh's close, a point where other tasks run

    def _fits(self, payload: bytes) -> bool:
        return self.max_message_bytes is None or len(payload) <= self.max_message_bytes

    # --- request / reply -------------------------------------------------------------------

    async def request(self, key: str, payload: bytes, *, timeout_s: float) -> bytes:
        """Query ``key`` with ``payload`` and return the first reply's bytes (see
        ``interface.Transport.request`` and the module docstring)."""
        if self._closed:
            raise TransportError(f"query on {key}: the session is closed")
        future: asyncio.Future[bytes] = self._loop.create_future()
        target = next((q for q in self._network.queryables if intersects(q.key_expr, key)), None)
        if target is None:
            self._network.post(_settle, future, NoResponder(f"no reply on {key}"))
        elif target.owner._fits(payload):
            target.open_queries.add(future)
            future.add_done_callback(target.open_queries.discard)
            self._network.post(self._deliver, target, key, bytes(payload), future)
        try:
            return await asyncio.wait_for(future, timeout_s)
        except TimeoutError as error:
            raise RequestTimeout(f"no reply on {key} within {timeout_s:.3f} s") from error

    def _deliver(
        self, target: _Queryable, key: str, payload: bytes, future: asyncio.Future[bytes]
    ) -> None:
        """Hand a query to ``target`` (a later loop turn than its ``request``)."""
        if future.done() or target not in target.owner._queryables:
            return

        def send(answer: bytes) -> None:
            if self._fits(answer):  # the querier's own message limit
                self._network.post(_settle, future, answer)

        release = nothing
        if target.admission is not None:
            refusal, release = target.admission.admit(key, len(payload))
            if refusal is not None:
                MemoryQuery(key, b"", send).reply(target.admission.bounds.refuse(refusal, payload))
                return
        target.handler(MemoryQuery(key, payload, send, release))

    def serve(
        self,
        key_expr: str,
        handler: Callable[[IncomingQuery], None],
        *,
        bounds: QueryBounds | None = None,
    ) -> None:
        """Call ``handler`` on the event loop for every query on ``key_expr`` (globs allowed);
        with ``bounds``, only for those within them (the others are answered here)."""
        _chunks(key_expr)
        admission = self._admission(bounds)
        queryable = _Queryable(self, key_expr, handler, admission)
        self._queryables.append(queryable)
        self._network.queryables.append(queryable)

    # --- publish / subscribe ---------------------------------------------------------------

    def publish(self, key: str, payload: bytes) -> None:
        """Put ``payload`` on ``key`` (fire and forget)."""
        data = bytes(payload)
        for subscriber in list(self._network.subscribers):
            if intersects(subscriber.key_expr, key) and subscriber.owner._fits(data):
                self._network.post(subscriber.handler, key, data)

    def subscribe(self, key_expr: str, handler: Callable[[str, bytes], None]) -> None:
        """Call ``handler(key, payload)`` on the event loop for every sample on ``key_expr``."""
        _chunks(key_expr)
        subscriber = _Watcher(self, key_expr, handler)
        self._watchers.append(subscriber)
        self._network.subscribers.append(subscriber)

    # --- liveliness --------------------------------------------------------------------------

    def declare_liveliness(self, key: str) -> Callable[[], None]:
        """Announce ``key`` as alive until close, or until the returned function is called."""
        _chunks(key)
        self._tokens.append(key)
        self._network.tokens[key] += 1
        if self._network.tokens[key] == 1:
            self._network._liveliness(key, True)
        withdrawn = False

        def withdraw() -> None:
            nonlocal withdrawn
            if not withdrawn and not self._closed:
                withdrawn = True
                self._withdraw(key)

        return withdraw

    def _withdraw(self, key: str) -> None:
        self._tokens.remove(key)
        self._network.tokens[key] -= 1
        if self._network.tokens[key] <= 0:
            del self._network.tokens[key]
            self._network._liveliness(key, False)

    def watch_liveliness(self, key_expr: str, handler: Callable[[str, bool], None]) -> None:
        """Call ``handler(key, alive)`` on the loop for tokens on ``key_expr``, current first."""
        _chunks(key_expr)
        for key in list(self._network.tokens):
            if intersects(key_expr, key):
                self._network.post(handler, key, True)
        watcher = _Watcher(self, key_expr, handler)
        self._watchers.append(watcher)
        self._network.watchers.append(watcher)


def _settle(future: asyncio.Future[bytes], outcome: bytes | BaseException) -> None:
    """Resolve a query's future with its reply or error, unless it already has an outcome."""
    if future.done():
        return
    if isinstance(outcome, BaseException):
        future.set_exception(outcome)
    else:
        future.set_result(outcome)
