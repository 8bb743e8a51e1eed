"""zenoh access control for edgeIS: what a device may do on the server's (or router's) links.

``server_access_control``: devices connect straight to the server, which enforces the rules on
its own links (zenoh ACL works in peer mode too; ``ingress`` is from a device, ``egress`` to it).
``router_access_control``: devices and servers meet at a site router (deploy/zenoh/router.json5),
which enforces the device rules below and lets only the named servers serve.
Default deny; a device, matched by its certificate common name (mutual TLS) or its zenoh user
name (usrpwd), may:

* query ``edgeis/v2/srv/*/<its name>/edgeis.Segmentation/*`` (Hello, Infer) and get the replies:
  the request keys carry the client id (``edgeis.protocol.keys``), so each device subject gets a
  rule of its own for its own name, and the server holds the request's ``client_id`` to the key's
  (``edgeis.server.admission``): a device can neither speak for another nor spend its budgets;
* watch liveliness ``edgeis/v1/alive/*`` and subscribe to ``edgeis/v1/stats/*``
  (server discovery), and receive the server's token, stats and queryable declarations.

Everything else is refused, notably a device declaring a queryable (impersonating a server or
intercepting other devices' frames), holding a liveliness token or publishing Stats (luring
other devices to a fake or busy server), querying a glob such as ``edgeis/v2/srv/**``, or
using the deprecated v1 request keys, which carry no client id to bind.

Rules match message kinds and key expressions, never payloads; binding works because the client
id is a key chunk. A device's name (CN or user name) is its client id. Replies are not a key
space anyone can subscribe to: zenoh routes a reply only to the session that asked.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from edgeis.protocol.envelope import SERVICE_SEGMENTATION
from edgeis.protocol.errors import InvalidKey
from edgeis.protocol.keys import KEY_PREFIX, REQUEST_PREFIX, validate_name
from edgeis.runtime import CommandParser

QUERY_KEYS = (f"{REQUEST_PREFIX}/srv/*/*/{SERVICE_SEGMENTATION}/*",)
"""Every device's request keys (what a router forwards to servers)."""
ALIVE_KEYS = (f"{KEY_PREFIX}/alive/*",)
STATS_KEYS = (f"{KEY_PREFIX}/stats/*",)
SERVER_KEYS = (f"{REQUEST_PREFIX}/srv/**",)


def device_query_keys(client_id: str) -> tuple[str, ...]:
    """The request keys of one device: its own client id's, on any server."""
    validate_name("client_id", client_id)
    return (f"{REQUEST_PREFIX}/srv/*/{client_id}/{SERVICE_SEGMENTATION}/*",)


@dataclass(frozen=True, kw_only=True)
class Subject:
    """Who a policy applies to; each list is OR, the lists combine as AND, an empty list: any."""

    id: str
    cert_common_names: tuple[str, ...] = ()
    usernames: tuple[str, ...] = ()
    interfaces: tuple[str, ...] = ()

    @property
    def names(self) -> tuple[str, ...]:
        """The names this subject matches, each the client id it may use."""
        return (*self.cert_common_names, *self.usernames)

    def to_json(self) -> dict[str, Any]:
        entry: dict[str, Any] = {"id": self.id}
        for name in ("cert_common_names", "usernames", "interfaces"):
            values = getattr(self, name)
            if values:
                entry[name] = list(values)
        return entry


def _rule(rule_id: str, flow: str, messages: Sequence[str], keys: Sequence[str]) -> dict[str, Any]:
    return {
        "id": rule_id,
        "permission": "allow",
        "flows": [flow],
        "messages": list(messages),
        "key_exprs": list(keys),
    }


DEVICE_RULES: tuple[dict[str, Any], ...] = (
    _rule("device-watches-stats", "ingress", ["declare_subscriber"], STATS_KEYS),
    _rule(
        "device-watches-liveliness",
        "ingress",
        ["declare_liveliness_subscriber", "liveliness_query"],
        ALIVE_KEYS,
    ),
    _rule("server-replies", "egress", ["reply", "declare_queryable"], SERVER_KEYS),
    _rule("server-publishes-stats", "egress", ["put"], STATS_KEYS),
    _rule("server-is-alive", "egress", ["liveliness_token"], ALIVE_KEYS),
)
"""What every device may send to the server (ingress) and receive from it (egress); each device
subject also gets ``device_query_rule`` for its own request keys."""


def device_query_rule(subject: Subject) -> dict[str, Any]:
    """The rule letting ``subject`` query the request keys of its own names only."""
    if not subject.names:
        raise ValueError(f"device subject {subject.id!r} names no certificate CN or user")
    keys = [key for name in subject.names for key in device_query_keys(name)]
    return _rule(f"{subject.id}-queries", "ingress", ["query"], keys)


SERVER_RULES: tuple[dict[str, Any], ...] = (
    _rule("server-serves", "ingress", ["declare_queryable", "reply"], SERVER_KEYS),
    _rule("server-publishes", "ingress", ["put"], STATS_KEYS),
    _rule("server-announces", "ingress", ["liveliness_token"], ALIVE_KEYS),
    _rule("router-forwards-queries", "egress", ["query"], QUERY_KEYS),
    _rule("router-forwards-interest", "egress", ["declare_subscriber"], STATS_KEYS),
    _rule(
        "router-forwards-liveliness-interest",
        "egress",
        ["declare_liveliness_subscriber", "liveliness_query"],
        ALIVE_KEYS,
    ),
)
"""On a site router: what an edge server may send to it (ingress) and receive (egress)."""


def _access_control(
    groups: Sequence[tuple[str, Sequence[dict[str, Any]], Sequence[Subject]]],
    devices: Sequence[Subject],
) -> dict[str, Any]:
    subjects = [subject for _, _, members in groups for subject in members]
    ids = [s.id for s in subjects]
    if len(set(ids)) != len(ids):
        raise ValueError(f"subject ids must be unique, got {ids}")
    rules, policies = [], []
    for name, group_rules, members in groups:
        if not members:
            raise ValueError(f"an access control list needs at least one {name} subject")
        rules += [dict(rule) for rule in group_rules]
        policies.append(
            {
                "id": name,
                "rules": [r["id"] for r in group_rules],
                "subjects": [m.id for m in members],
            }
        )
    for device in devices:  # each device's own request keys
        rule = device_query_rule(device)
        rules.append(rule)
        policies.append({"id": rule["id"], "rules": [rule["id"]], "subjects": [device.id]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": [s.to_json() for s in subjects],
        "policies": policies,
    }


def device_subjects(
    cert_common_names: Sequence[str] = (), usernames: Sequence[str] = ()
) -> list[Subject]:
    """One subject per device name (its client id), so each may use only its own keys."""
    subjects = [Subject(id=f"cn-{name}", cert_common_names=(name,)) for name in cert_common_names]
    subjects += [Subject(id=f"user-{name}", usernames=(name,)) for name in usernames]
    for subject in subjects:
        try:
            validate_name("client_id", subject.names[0])
        except InvalidKey as error:
            raise ValueError(f"a device name is its client id: {error}") from None
    return subjects


def server_access_control(devices: Sequence[Subject]) -> dict[str, Any]:
    """zenoh's ``access_control`` object for an edge server serving ``devices`` (default deny)."""
    return _access_control([("devices", DEVICE_RULES, devices)], devices)


def router_access_control(devices: Sequence[Subject], servers: Sequence[Subject]) -> dict[str, Any]:
    """The ``access_control`` object for a site router between ``devices`` and edge ``servers``.

    Devices get the same rights as on a server's own links; servers may serve queries, publish
    Stats and hold liveliness tokens, and hear the devices' queries and interest. A device that
    tries to serve or publish is refused by the router, so other devices never see it.
    """
    groups = [("devices", DEVICE_RULES, devices), ("servers", SERVER_RULES, servers)]
    return _access_control(groups, devices)


def main(argv: Sequence[str] | None = None) -> int:
    """Print an ACL for the server: ``python -m edgeis.security acl --cn cam-1 --cn cam-2``."""
    parser = CommandParser(prog="python -m edgeis.security acl", description=__doc__)
    parser.add_argument("--cn", action="append", default=[], help="device certificate CN")
    parser.add_argument("--user", action="append", default=[], help="device zenoh user name")
    parser.add_argument(
        "--server-cn",
        action="append",
        default=[],
        help="for a site router: edge server certificate CN (the ACL then goes on the router)",
    )
    args = parser.parse_args(argv)
    if not args.cn and not args.user:
        parser.error("name at least one device: --cn NAME or --user NAME")
    try:
        subjects = device_subjects(args.cn, args.user)
    except ValueError as error:
        parser.error(str(error))
    if args.server_cn:
        servers = [Subject(id="servers-by-certificate", cert_common_names=tuple(args.server_cn))]
        print(json.dumps(router_access_control(subjects, servers), indent=2))
    else:
        print(json.dumps(server_access_control(subjects), indent=2))
    return 0
