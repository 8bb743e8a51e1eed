"""zenoh-python (synchronous, callbacks on zenoh's threads) bridged into asyncio.

Every zenoh callback does the least it can on zenoh's thread — copy the payload out and post the
event to the event loop with ``loop.call_soon_threadsafe`` — so zenoh is never blocked by Python
work and all application code runs on the loop. Requests are ``session.get`` calls whose replies
resolve an ``asyncio.Future``; a query with no responder finishes at once and raises
``NoResponder``; one that outlives its timeout raises ``RequestTimeout``.

A bounded queryable (``bounds.QueryBounds``) admits each query in its callback, on zenoh's thread,
and answers the ones beyond the bounds there at once, so a flood never queues unbounded work or
memory for the loop. The size of one payload is checked there too, on every path it can arrive by
(TCP, TLS, shared memory). ``AsyncZenoh`` is the zenoh implementation of ``interface.Transport``.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import zenoh

from edgeis.transport.bounds import BoundedQueryables, QueryBounds, nothing
from edgeis.transport.errors import NoResponder, RequestTimeout, TransportError
from edgeis.transport.interface import IncomingQuery
from edgeis.transport.settings import ZenohSettings

log = logging.getLogger(__name__)

# How much longer zenoh keeps a query open than the caller waits for it (s).
_TIMEOUT_GRACE_S = 0.5


def _post(loop: asyncio.AbstractEventLoop, callback: Callable[..., Any], *args: Any) -> None:
    """Run ``callback(*args)`` on ``loop`` from a foreign thread; a closed loop drops the event."""
    if loop.is_closed():
        return
    try:
        loop.call_soon_threadsafe(callback, *args)
    except RuntimeError:
        # The loop closed between the check and the call (shutdown race): nobody is left to tell.
        log.debug("event loop closed; dropped a zenoh event")


@dataclass(eq=False)
class ZenohQuery:
    """A zenoh query delivered to a served key (an ``interface.IncomingQuery``)."""

    key: str
    payload: bytes
    _query: zenoh.Query = field(repr=False)
    _answered: bool = field(default=False, repr=False)
    _release: Callable[[], None] = field(default=nothing, repr=False)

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


class AsyncZenoh(BoundedQueryables):
    """One zenoh session used from asyncio (a ``Transport``).

    Open with ``await AsyncZenoh.open(settings)``.
    """

    def __init__(self, session: zenoh.Session, loop: asyncio.AbstractEventLoop) -> None:
        super().__init__()
        self._session = session
        self._loop = loop
        self._declared: list[Any] = []
        self._closed = False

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

    def serve(
        self,
        key_expr: str,
        handler: Callable[[IncomingQuery], None],
        *,
        bounds: QueryBounds | None = None,
    ) -> None:
        """Call ``handler`` on the event loop for every query on ``key_expr`` (globs allowed);
        with ``bounds``, only for those within them (the others are answered here)."""
        admission = self._admission(bounds)

        def on_query(query: zenoh.Query) -> None:  # zenoh thread
            payload = query.payload.to_bytes() if query.payload is not None else b""
            key = str(query.key_expr)
            release = nothing
            if admission is not None:
                refusal, release = admission.admit(key, len(payload))
                if refusal is not None:
                    answer = admission.bounds.refuse(refusal, payload)
                    ZenohQuery(key, b"", query).reply(answer)
                    return
            _post(self._loop, handler, ZenohQuery(key, payload, query, _release=release))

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
