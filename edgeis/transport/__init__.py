"""Transport: sessions on a network of sessions, request/reply, samples and liveliness, on asyncio.

Modules, from the bottom up:

* ``errors``: ``TransportError`` and its children ``RequestTimeout`` and ``NoResponder``.
* ``bounds``: ``QueryBounds`` and the ``Admission`` counts of a bounded queryable, ``Refusal``.
* ``settings``: ``ZenohSettings``, how to reach the zenoh network, and its command-line flags.
* ``interface``: the ``Transport`` and ``IncomingQuery`` Protocols the server, the device and the
  load test use, and ``Connector`` (settings -> an open session).
* ``bridge``: ``AsyncZenoh``, zenoh sessions bridged into asyncio (the only module that imports
  zenoh for sessions).
* ``memory``: ``MemoryNetwork`` and its ``MemoryTransport`` sessions, the same behaviour in one
  process without sockets, for tests.
"""

from edgeis.transport.bounds import QueryBounds, Refusal
from edgeis.transport.bridge import AsyncZenoh
from edgeis.transport.errors import NoResponder, RequestTimeout, TransportError
from edgeis.transport.interface import Connector, IncomingQuery, Transport
from edgeis.transport.memory import MemoryNetwork, MemoryTransport
from edgeis.transport.settings import ZenohSettings, add_zenoh_arguments, zenoh_settings_from_args

__all__ = [
    "AsyncZenoh",
    "Connector",
    "IncomingQuery",
    "MemoryNetwork",
    "MemoryTransport",
    "NoResponder",
    "QueryBounds",
    "Refusal",
    "RequestTimeout",
    "Transport",
    "TransportError",
    "ZenohSettings",
    "add_zenoh_arguments",
    "zenoh_settings_from_args",
]
