"""Who is asking, and may they: identities, Hello before Infer, and the per-identity budgets.

A request's identity is the client id its key carries (the v2 layout), which a zenoh access
control rule can bind to the device's authenticated name (``edgeis.security.acl``); the request's
own ``client_id`` must equal it. A v1 key carries none: then the identity is the ``client_id`` the
request declares, which nothing checks (served for one more version, with a warning per client).

Every budget is charged to the identity: its request rate (``rate_limit_per_s``), and its decoded
pixel rate (``decode_pixels_per_s``, pixel-scans, see ``imageguard``). An Infer is served only
after its identity has said Hello, and Hellos from identities the server does not know yet share
one server-wide bucket (``new_clients_per_s``), so a client that invents a fresh id per request
to escape its rate limit is held to that rate instead. And an identity has at most
``max_inflight_per_client`` Infers being decoded, queued or run at once, so one client's
admitted requests cannot fill the model's queue for the others.

Details of refusals are the fixed phrases of ``Reason`` after the offending field's name.
"""

from __future__ import annotations

import contextlib
import enum
import logging
from collections import Counter, OrderedDict
from collections.abc import Iterator

from edgeis.protocol import RequestKey, StatusCode
from edgeis.server.config import ServerConfig
from edgeis.server.inference import RequestFailed
from edgeis.server.ratelimit import RateLimiter

log = logging.getLogger(__name__)

MAX_GREETED = 4096  # identities remembered as having said Hello (least recent forgotten)
MAX_V1_WARNINGS = 32  # v1 clients named in the log (a flood of fresh ids must not flood it)
_NEW_CLIENTS = "new clients"  # the bucket key of the server-wide bucket for unknown identities


class Reason(enum.Enum):
    """The fixed vocabulary of refusal details; ``refusal(field, reason)`` builds one."""

    NOT_SERVED = "is not served here"
    CANNOT_OPEN = "cannot be opened"
    UNDECODABLE = "cannot be decoded"
    TOO_COSTLY = "would cost too much to decode"
    TOO_LARGE = "is over the size limit"
    BUSY = "cannot be taken now, the server is busy"
    OVER_BUDGET = "is over its budget"
    HELLO_FIRST = "has not said Hello to this server"
    KEY_MISMATCH = "differs from the client id of the request key"
    DEADLINE = "outlasted the request's deadline"
    NOT_PREPARED = "is not open on this server"
    OUT_OF_RANGE = "is outside the source"
    MISMATCHED_FRAME = "does not match the source's frame"
    INTERNAL = "failed inside the server"


def refusal(field: str, reason: Reason) -> str:
    """A reply detail: the offending field's name and a fixed reason, e.g.
    ``source_ref: is not served here``."""
    return f"{field}: {reason.value}"


class Admission:
    """Identities, Hello state and per-identity budgets of one server (event-loop thread only)."""

    def __init__(self, config: ServerConfig) -> None:
        self.config = config
        self.rate = (
            None
            if config.rate_limit_per_s is None
            else RateLimiter(rate_per_s=config.rate_limit_per_s, burst=config.rate_limit_burst)
        )
        self.decode = (
            None
            if config.decode_pixels_per_s is None
            else RateLimiter(
                rate_per_s=config.decode_pixels_per_s, burst=config.decode_pixels_burst
            )
        )
        self.new_clients = RateLimiter(
            rate_per_s=config.new_clients_per_s, burst=config.new_clients_burst
        )
        self._greeted: OrderedDict[str, None] = OrderedDict()
        self._working: Counter[str] = Counter()
        self._warned_v1: dict[str, None] = {}

    def identify(self, key: RequestKey, client_id: str) -> str:
        """The identity a request is charged to. A v2 request whose ``client_id`` is not its
        key's is charged to the key's identity and refused (INVALID_ARGUMENT)."""
        if key.client_id is None:
            self._warn_v1(client_id)
            return client_id
        if client_id != key.client_id:
            self.admit(key.client_id)
            detail = refusal("client_id", Reason.KEY_MISMATCH)
            raise RequestFailed(StatusCode.INVALID_ARGUMENT, detail)
        return key.client_id

    def admit(self, identity: str) -> None:
        """RequestFailed(RESOURCE_EXHAUSTED) if ``identity`` is over its request rate."""
        limiter = self.rate
        if limiter is None or limiter.allow(identity):
            return
        raise RequestFailed(
            StatusCode.RESOURCE_EXHAUSTED,
            f"client {identity!r} is over its rate limit of {limiter.rate_per_s:g} requests/s "
            f"(burst {limiter.burst:g}); retry in {limiter.retry_after_s(identity):.2f} s",
        )

    def hello(self, identity: str) -> None:
        """Record ``identity``'s Hello; one the server does not know spends a token of the
        server-wide new-client bucket (RESOURCE_EXHAUSTED when it is empty)."""
        if identity in self._greeted:
            self._greeted.move_to_end(identity)
            return
        if not self.new_clients.allow(_NEW_CLIENTS):
            raise RequestFailed(StatusCode.RESOURCE_EXHAUSTED, refusal("client_id", Reason.BUSY))
        self._greeted[identity] = None
        if len(self._greeted) > MAX_GREETED:
            self._greeted.popitem(last=False)

    def require_hello(self, identity: str) -> None:
        """RequestFailed(INVALID_ARGUMENT) unless ``identity`` has said Hello."""
        if identity not in self._greeted:
            detail = refusal("client_id", Reason.HELLO_FIRST)
            raise RequestFailed(StatusCode.INVALID_ARGUMENT, detail)
        self._greeted.move_to_end(identity)

    def charge_decode(self, identity: str, cost_px: int) -> None:
        """Spend ``cost_px`` pixel-scans of ``identity``'s decode budget (RESOURCE_EXHAUSTED if
        it has not that much left; an image over the whole burst is TOO_COSTLY)."""
        budget = self.decode
        if budget is None:
            return
        if cost_px > budget.burst:
            raise RequestFailed(StatusCode.INVALID_ARGUMENT, refusal("image", Reason.TOO_COSTLY))
        if not budget.allow(identity, cost=cost_px):
            raise RequestFailed(StatusCode.RESOURCE_EXHAUSTED, refusal("image", Reason.OVER_BUDGET))

    @contextlib.contextmanager
    def working_for(self, identity: str) -> Iterator[None]:
        """Hold one of ``identity``'s in-flight Infer places for the ``with`` block
        (RESOURCE_EXHAUSTED when it holds ``max_inflight_per_client`` already)."""
        if self._working[identity] >= self.config.max_inflight_per_client:
            raise RequestFailed(StatusCode.RESOURCE_EXHAUSTED, refusal("request", Reason.BUSY))
        self._working[identity] += 1
        try:
            yield
        finally:
            self._working[identity] -= 1
            if self._working[identity] <= 0:
                del self._working[identity]

    def _warn_v1(self, client_id: str) -> None:
        """Warn once per v1 client, for the first MAX_V1_WARNINGS of them."""
        if client_id in self._warned_v1 or len(self._warned_v1) > MAX_V1_WARNINGS:
            return
        self._warned_v1[client_id] = None
        if len(self._warned_v1) > MAX_V1_WARNINGS:
            log.warning("more clients use the v1 request keys; they are not named one by one")
            return
        log.warning(
            "client %r uses the deprecated v1 request keys (no client id in the key, so its "
            "identity cannot be bound to its link); the next version serves v2 keys only",
            client_id,
        )
