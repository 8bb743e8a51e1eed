"""zenoh-python (synchronous, callbacks on zenoh's threads) bridged into asyncio.

Every zenoh callback does the least it can on zenoh's thread — copy the payload out and post the
event to the event loop with ``loop.call_soon_threadsafe`` — so zenoh is never blocked by Python
work and all application code runs on the loop. Requests are ``session.get`` calls whose replies
resolve an ``asyncio.Future``; a query with no responder finishes at once and raises
``NoResponder``; one that outlives its timeout raises ``RequestTimeout``.

A queryable may be bounded (``QueryBounds``): its callback counts the queries it has handed to the
loop and not yet answered, and their payload bytes, and answers the ones beyond the bounds on
zenoh's thread at once, so a flood never queues unbounded work or memory for the loop. The size of
one payload is checked there too, on every path it can arrive by (TCP, TLS, shared memory).
"""

from __future__ import annotations

import asyncio
import enum
import logging
import threading
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import zenoh

from edgeis.transport.settings import ZenohSettings

log = logging.getLogger(__name__)

# How much longer zenoh keeps a query open than the caller waits for it (s).
_TIMEOUT_GRACE_S = 0.5


class TransportError(Exception):
    """A request could not be carried out by the transport."""


class RequestTimeout(TransportError):
    """No reply arrived within the request's timeout."""


class NoResponder(TransportError):
    """The query finished without any reply: nobody serves that key."""


def _post(loop: asyncio.AbstractEventLoop, callback: Callable[..., Any], *args: Any) -> None:
    """Run ``callback(*args)`` on ``loop`` from a foreign thread; a closed loop drops the event."""
    if loop.is_closed():
        return
    try:
        loop.call_soon_threadsafe(callback, *args)
    except RuntimeError:
        # The loop closed between the check and the call (shutdown race): nobody is left to tell.
        log.debug("event loop closed; dropped a zenoh event")


class Refusal(enum.Enum):
    """Why a bounded queryable answered a query on zenoh's thread."""

    TOO_LARGE = "payload over the size limit"
    OVERLOADED = "too many queries, or bytes, waiting"
    SOURCE_OVERLOADED = "too many queries of one source waiting"


@dataclass(frozen=True, kw_only=True)
class QueryBounds:
    """What a queryable lets through to the loop (see the module docstring).

    max_queries: queries handed to the loop and not yet answered. max_bytes: their payload bytes.
    max_payload_bytes: one query's payload. max_per_source: queries of one source waiting, where
    ``source_of(key)`` names a query's source (None: no per-source bound).
    refuse: ``(refusal, payload) -> reply bytes``, called on zenoh's thread for a query refused.
    """

    max_queries: int
    max_bytes: int
    max_payload_bytes: int
    refuse: Callable[[Refusal, bytes], bytes]
    max_per_source: int | None = None
    source_of: Callable[[str], str] | None = None


class _Admission:
    """The counts a bounded queryable keeps, shared by zenoh's threads and the loop's."""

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
                return refusal, _nothing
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


def _nothing() -> None:
    return None


@dataclass(eq=False)
class IncomingQuery:
    """A query delivered to a served key, handled on the event loop thread.

    key: the concrete key expression queried. payload: the request bytes (b"" when none).
    Call ``reply`` exactly once; later calls are ignored.
    """

    key: str
    payload: bytes
    _query: zenoh.Query = field(repr=False)
    _answered: bool = field(default=False, repr=False)
    _release: Callable[[], None] = field(default=_nothing, repr=False)

    def reply(self, payload: bytes) -> None:
        """Send ``payload`` as the reply and finish the query."""
        self._finish(lambda: self._query.reply(self._query.key_expr, payload))

    def _finish(self, send: Callable[[], None]) -> None:
        if self._answered:
            return
        self._answered = True
        try:
            send()
        except zenoh.ZError as error:
            # The querier may have gone (timeout, disconnect) or queried with a glob key.
            log.warning("could not reply to query on %s: %s", self.key, error)
        finally:
            self._query.drop()
            self._release()


class AsyncZenoh:
    """One zenoh session used from asyncio. Open with ``await AsyncZenoh.open(settings)``."""

    def __init__(self, session: zenoh.Session, loop: asyncio.AbstractEventLoop) -> None:
        self._session = session
        self._loop = loop
        self._declared: list[Any] = []
        self._closed = False
        self._admissions: list[_Admission] = []

    @classmethod
    async def open(cls, settings: ZenohSettings) -> AsyncZenoh:
        """Open a session (in a worker thread: opening connects and may take a moment)."""
        config = settings.to_zenoh_config()
        session = await asyncio.to_thread(zenoh.open, config)
        return cls(session, asyncio.get_running_loop())

    async def __aenter__(self) -> AsyncZenoh:
        return self

    async def __aexit__(self, *exc_info: object) -> None:
        await self.close()

    @property
    def session_id(self) -> str:
        """This session's zenoh id, as text."""
        return str(self._session.info.zid())

    async def close(self) -> None:
        """Undeclare everything this session declared, then close it."""
        if self._closed:
            return
        self._closed = True
        for entity in reversed(self._declared):
            entity.undeclare()
        self._declared.clear()
        await asyncio.to_thread(self._session.close)

    # --- request / reply -------------------------------------------------------------------

    async def request(self, key: str, payload: bytes, *, timeout_s: float) -> bytes:
        """Query ``key`` with ``payload`` and return the first reply's bytes.

        Raises NoResponder when nobody serves the key, RequestTimeout after ``timeout_s``
        seconds without a reply, TransportError when the responder answered with a zenoh error.
        """
        future: asyncio.Future[bytes] = self._loop.create_future()

        def settle(outcome: bytes | BaseException) -> None:
            if future.done():
                return
            if isinstance(outcome, BaseException):
                future.set_exception(outcome)
            else:
                future.set_result(outcome)

        def on_reply(reply: zenoh.Reply) -> None:  # zenoh thread
            if reply.ok is not None:
                _post(self._loop, settle, reply.ok.payload.to_bytes())
            else:
                detail = reply.err.payload.to_bytes().decode("utf-8", "replace")
                _post(self._loop, settle, TransportError(f"error reply on {key}: {detail}"))

        def on_done() -> None:  # zenoh thread: the query is finalised, no more replies
            _post(self._loop, settle, NoResponder(f"no reply on {key}"))

        self._session.get(
            key,
            zenoh.handlers.Callback(on_reply, on_done),
            payload=payload,
            # zenoh's own timeout fires later than ours, so a late zenoh "Timeout" error reply
            # never races the RequestTimeout raised below.
            timeout=timeout_s + _TIMEOUT_GRACE_S,
        )
        try:
            return await asyncio.wait_for(future, timeout_s)
        except TimeoutError as error:
            raise RequestTimeout(f"no reply on {key} within {timeout_s:.3f} s") from error

    @property
    def waiting_queries(self) -> tuple[int, int]:
        """(queries, payload bytes) the bounded queryables have handed to the loop, unanswered."""
        return (
            sum(a.queries for a in self._admissions),
            sum(a.bytes for a in self._admissions),
        )

    def refused_queries(self) -> Counter[Refusal]:
        """Queries the bounded queryables answered on zenoh's thread, by reason."""
        total: Counter[Refusal] = Counter()
        for admission in self._admissions:
            total.update(admission.refused)
        return total

    def serve(
        self,
        key_expr: str,
        handler: Callable[[IncomingQuery], None],
        *,
        bounds: QueryBounds | None = None,
    ) -> None:
        """Call ``handler`` on the event loop for every query on ``key_expr`` (globs allowed);
        with ``bounds``, only for those within them (the others are answered here)."""
        admission = _Admission(bounds) if bounds is not None else None
        if admission is not None:
            self._admissions.append(admission)

        def on_query(query: zenoh.Query) -> None:  # zenoh thread
            payload = query.payload.to_bytes() if query.payload is not None else b""
            key = str(query.key_expr)
            release = _nothing
            if admission is not None:
                refusal, release = admission.admit(key, len(payload))
                if refusal is not None:
                    answer = admission.bounds.refuse(refusal, payload)
                    IncomingQuery(key, b"", query).reply(answer)
                    return
            _post(self._loop, handler, IncomingQuery(key, payload, query, _release=release))

        queryable = self._session.declare_queryable(
            key_expr, zenoh.handlers.Callback(on_query), complete=True
        )
        self._declared.append(queryable)

    # --- publish / subscribe ---------------------------------------------------------------

    def publish(self, key: str, payload: bytes) -> None:
        """Put ``payload`` on ``key`` (fire and forget)."""
        self._session.put(key, payload)

    def subscribe(self, key_expr: str, handler: Callable[[str, bytes], None]) -> None:
        """Call ``handler(key, payload)`` on the event loop for every sample on ``key_expr``."""

        def on_sample(sample: zenoh.Sample) -> None:  # zenoh thread
            _post(self._loop, handler, str(sample.key_expr), sample.payload.to_bytes())

        self._declared.append(
            self._session.declare_subscriber(key_expr, zenoh.handlers.Callback(on_sample))
        )

    # --- liveliness --------------------------------------------------------------------------

    def declare_liveliness(self, key: str) -> Callable[[], None]:
        """Announce ``key`` as alive until close, or until the returned function is called."""
        token = self._session.liveliness().declare_token(key)
        self._declared.append(token)

        def withdraw() -> None:
            if token in self._declared:
                self._declared.remove(token)
                token.undeclare()

        return withdraw

    def watch_liveliness(self, key_expr: str, handler: Callable[[str, bool], None]) -> None:
        """Call ``handler(key, alive)`` on the loop for tokens on ``key_expr``, current first."""

        def on_sample(sample: zenoh.Sample) -> None:  # zenoh thread
            alive = sample.kind == zenoh.SampleKind.PUT
            _post(self._loop, handler, str(sample.key_expr), alive)

        subscriber = self._session.liveliness().declare_subscriber(
            key_expr, zenoh.handlers.Callback(on_sample), history=True
        )
        self._declared.append(subscriber)
