"""What the server, the device and the load test need of a transport, as typing Protocols.

A ``Transport`` is one session on a network of sessions: it queries keys and serves them
(request/reply with a time-out), puts and subscribes to samples, and announces and watches
liveliness tokens. Handlers and callbacks always run on the event loop that opened the session,
never inside the call that caused them. Two implementations: ``AsyncZenoh`` (``bridge``: zenoh
sessions) and ``MemoryTransport`` (``memory``: sessions of one in-process ``MemoryNetwork``, for
tests). Both raise the errors of ``errors`` and bound served keys with ``bounds.QueryBounds``.

A ``Connector`` opens a session from ``ZenohSettings``: ``AsyncZenoh.open`` connects to the
endpoints; ``MemoryNetwork.open`` joins its network and honours ``max_message_bytes``.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Awaitable, Callable
from typing import Protocol, Self

from edgeis.transport.bounds import QueryBounds, Refusal
from edgeis.transport.settings import ZenohSettings


class IncomingQuery(Protocol):
    """A query delivered to a served key, handled on the event loop.

    key: the concrete key queried. payload: the request bytes (b"" when none). ``reply`` sends the
    answer and finishes the query; call it once (later calls are ignored). Instances hash by
    identity, so a server can keep the ones it has not answered yet.
    """

    key: str
    payload: bytes

    def reply(self, payload: bytes) -> None: ...


class Transport(Protocol):
    """One session on the network (see the module docstring). Close it, or use ``async with``."""

    @property
    def session_id(self) -> str:
        """This session's id on the network, as text."""
        ...

    async def close(self) -> None:
        """Undeclare everything this session declared, then leave the network (idempotent)."""
        ...

    async def __aenter__(self) -> Self: ...

    async def __aexit__(self, *exc_info: object) -> None: ...

    async def request(self, key: str, payload: bytes, *, timeout_s: float) -> bytes:
        """Query ``key`` with ``payload`` and return the first reply's bytes.

        Raises NoResponder when nobody serves the key, RequestTimeout after ``timeout_s``
        seconds without a reply, TransportError when the query failed in the transport.
        """
        ...

    def serve(
        self,
        key_expr: str,
        handler: Callable[[IncomingQuery], None],
        *,
        bounds: QueryBounds | None = None,
    ) -> None:
        """Call ``handler`` on the event loop for every query on ``key_expr`` (globs allowed);
        with ``bounds``, only for those within them (the others are answered by the transport)."""
        ...

    @property
    def waiting_queries(self) -> tuple[int, int]:
        """(queries, payload bytes) the bounded queryables have handed to the loop, unanswered."""
        ...

    def refused_queries(self) -> Counter[Refusal]:
        """Queries the bounded queryables answered in the transport, by reason."""
        ...

    def publish(self, key: str, payload: bytes) -> None:
        """Put ``payload`` on ``key`` (fire and forget)."""
        ...

    def subscribe(self, key_expr: str, handler: Callable[[str, bytes], None]) -> None:
        """Call ``handler(key, payload)`` on the event loop for every sample on ``key_expr``."""
        ...

    def declare_liveliness(self, key: str) -> Callable[[], None]:
        """Announce ``key`` as alive until close, or until the returned function is called."""
        ...

    def watch_liveliness(self, key_expr: str, handler: Callable[[str, bool], None]) -> None:
        """Call ``handler(key, alive)`` on the loop for tokens on ``key_expr``, current first."""
        ...


Connector = Callable[[ZenohSettings], Awaitable[Transport]]
"""Opens a session from its settings: ``AsyncZenoh.open`` or a ``MemoryNetwork``'s ``open``."""
