"""Transport: zenoh sessions bridged into asyncio (the only place that imports zenoh)."""

from edgeis.transport.bridge import (
    AsyncZenoh,
    IncomingQuery,
    NoResponder,
    QueryBounds,
    Refusal,
    RequestTimeout,
    TransportError,
)
from edgeis.transport.settings import ZenohSettings, add_zenoh_arguments, zenoh_settings_from_args

__all__ = [
    "AsyncZenoh",
    "IncomingQuery",
    "NoResponder",
    "QueryBounds",
    "Refusal",
    "RequestTimeout",
    "TransportError",
    "ZenohSettings",
    "add_zenoh_arguments",
    "zenoh_settings_from_args",
]
