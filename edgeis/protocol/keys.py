"""Zenoh key expressions used by edgeIS (pure string functions).

The key expressions, and what each is for::

    edgeis/v2/srv/{server_id}/{client_id}/{service}/{method}
                                                   a request: a client's get on one server
    edgeis/v2/srv/{server_id}/*/{service}/*        the queryable a server declares per service
    edgeis/v1/srv/{server_id}/{service}/{method}   a request in the deprecated v1 layout
    edgeis/v1/srv/{server_id}/{service}/*          the queryable a server keeps for v1 devices
    edgeis/v1/alive/{server_id}                    a server's liveliness token
    edgeis/v1/alive/*                              what clients watch to discover servers
    edgeis/v1/stats/{server_id}                    where a server publishes its Stats
    edgeis/v1/stats/*                              what a monitor subscribes to

``server_id``, ``client_id``, ``service`` and ``method`` are names: 1..64 characters of
``[A-Za-z0-9_.-]``, so each is one key chunk with no wildcard or separator in it.

The request layout's version (``v2``) is not ``PROTOCOL_VERSION``: it moves only when the key
layout changes, so peers of different protocol versions still reach each other and get a
VERSION_MISMATCH reply instead of silence. ``v2`` puts the client id in the key, where a zenoh
access control rule (matching keys, never payloads) can bind it to the device's authenticated
name; the server then holds the request's ``client_id`` to it. Liveliness and Stats keys did not
change and stay under ``edgeis/v1``. A v1 request key carries no client id: servers still serve it
for one version, as deprecated.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from .errors import InvalidKey

KEY_PREFIX = "edgeis/v1"
REQUEST_PREFIX = "edgeis/v2"
"""Prefix of the current request key layout (with the client id); KEY_PREFIX is v1's."""
LIVELINESS_PATTERN = f"{KEY_PREFIX}/alive/*"
STATS_PATTERN = f"{KEY_PREFIX}/stats/*"

NAME_MAX_CHARS = 64
NAME_RE = re.compile(rf"[A-Za-z0-9_.\-]{{1,{NAME_MAX_CHARS}}}")
NAME_RULE = f"1..{NAME_MAX_CHARS} characters of A-Z a-z 0-9 _ . -"


def is_valid_name(value: object) -> bool:
    """Whether ``value`` is a str usable as one key chunk (see the module docstring)."""
    return isinstance(value, str) and NAME_RE.fullmatch(value) is not None


def validate_name(kind: str, value: str) -> str:
    """``value`` if it is a valid name, else InvalidKey naming ``kind`` (e.g. "server_id")."""
    if not is_valid_name(value):
        raise InvalidKey(f"{kind} {value!r} is not a valid name ({NAME_RULE})")
    return value


@dataclass(frozen=True)
class RequestKey:
    """A parsed request key. client_id: the id the key carries (None in the v1 layout).
    layout: 1 or 2, the key layout's version."""

    server_id: str
    service: str
    method: str
    client_id: str | None
    layout: int


def client_query_key(server_id: str, client_id: str, service: str, method: str) -> str:
    """Key client ``client_id`` queries to call ``service/method`` on one server (v2 layout)."""
    validate_name("server_id", server_id)
    validate_name("client_id", client_id)
    validate_name("service", service)
    validate_name("method", method)
    return f"{REQUEST_PREFIX}/srv/{server_id}/{client_id}/{service}/{method}"


def client_queryable_key(server_id: str, service: str) -> str:
    """Key expression a server declares for every client and method of ``service`` (v2)."""
    validate_name("server_id", server_id)
    validate_name("service", service)
    return f"{REQUEST_PREFIX}/srv/{server_id}/*/{service}/*"


def parse_request_key(key: str) -> RequestKey:
    """The parts of a request key in either layout; InvalidKey if it is neither."""
    parts = key.split("/") if isinstance(key, str) else []
    if len(parts) == 7 and "/".join(parts[:3]) == f"{REQUEST_PREFIX}/srv":
        server_id, client_id, service, method = parts[3:]
        validate_name("client_id", client_id)
        layout = 2
    elif len(parts) == 6 and "/".join(parts[:3]) == f"{KEY_PREFIX}/srv":
        server_id, service, method = parts[3:]
        client_id, layout = None, 1
    else:
        raise InvalidKey(
            f"not a request key ({REQUEST_PREFIX}/srv/<server>/<client>/<service>/<method>)"
        )
    validate_name("server_id", server_id)
    validate_name("service", service)
    validate_name("method", method)
    return RequestKey(server_id, service, method, client_id, layout)


def server_query_key(server_id: str, service: str, method: str) -> str:
    """Key a v1 client queries to call ``service/method`` on one server (deprecated layout)."""
    validate_name("server_id", server_id)
    validate_name("service", service)
    validate_name("method", method)
    return f"{KEY_PREFIX}/srv/{server_id}/{service}/{method}"


def server_queryable_key(server_id: str, service: str) -> str:
    """Key expression a server declares for v1 requests: every method of ``service``."""
    validate_name("server_id", server_id)
    validate_name("service", service)
    return f"{KEY_PREFIX}/srv/{server_id}/{service}/*"


def parse_query_key(key: str) -> tuple[str, str, str]:
    """(server_id, service, method) of a v1 request key; InvalidKey if it is not one."""
    parts = key.split("/") if isinstance(key, str) else []
    if len(parts) != 6 or "/".join(parts[:3]) != f"{KEY_PREFIX}/srv":
        raise InvalidKey(f"{key!r} is not a request key ({KEY_PREFIX}/srv/<server>/<svc>/<method>)")
    server_id, service, method = parts[3:]
    validate_name("server_id", server_id)
    validate_name("service", service)
    validate_name("method", method)
    return server_id, service, method


def server_liveliness_key(server_id: str) -> str:
    """Key of the liveliness token a server holds while it is up."""
    return f"{KEY_PREFIX}/alive/{validate_name('server_id', server_id)}"


def server_id_from_liveliness_key(key: str) -> str:
    """The server id in a liveliness key; InvalidKey if ``key`` is not one."""
    return _last_chunk(key, f"{KEY_PREFIX}/alive/")


def server_stats_key(server_id: str) -> str:
    """Key a server publishes its ``Stats`` on."""
    return f"{KEY_PREFIX}/stats/{validate_name('server_id', server_id)}"


def server_id_from_stats_key(key: str) -> str:
    """The server id in a stats key; InvalidKey if ``key`` is not one."""
    return _last_chunk(key, f"{KEY_PREFIX}/stats/")


def _last_chunk(key: str, prefix: str) -> str:
    if not isinstance(key, str) or not key.startswith(prefix):
        raise InvalidKey(f"{key!r} does not start with {prefix!r}")
    return validate_name("server_id", key[len(prefix) :])
