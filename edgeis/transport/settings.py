"""How to reach the zenoh network: mode, endpoints, scouting — one builder for every entry point.

Defaults work on one machine with multicast scouting off: the server listens on
``tcp/127.0.0.1:7447`` and clients connect there. In a deployment, point clients at the edge
node's address (or at a zenoh router) with ``--connect``, or pass a full zenoh JSON5 file with
``--zenoh-config`` (it replaces the entry point's session defaults; flags given on the command
line override the file).

Security (see ``edgeis.security`` and the README): ``tls`` (TLS or mutual TLS on ``tls/HOST:PORT``
endpoints), ``usrpwd`` (user-password authentication), ``access_control_file`` (a JSON5 file
holding zenoh's ``access_control`` object) and ``max_message_bytes`` (zenoh drops any message
larger than this before the application sees it) come from the TOML tables ``[zenoh.tls]`` and
``[zenoh.usrpwd]`` and keys of ``[zenoh]``.

Shared memory (``shared_memory``, ``shared_memory_pool_bytes``): zenoh turns it on by default, and
a session that accepts it maps every shared-memory segment a peer on the same host sends from (a
16 MiB pool by default), which stays mapped after that peer leaves (zenoh 1.10: 60 device
sessions grew a server by 1.1 GiB of mapped segments, freed only at exit). No zenoh setting
bounds that, so servers turn shared memory off unless their configuration turns it on
(``edgeis.server``), which is for trusted devices on the server's own host only; the pool size
bounds only the session's own segment. Devices keep zenoh's default.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import zenoh

from edgeis.security.links import TlsSettings, UserPassword

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
Mode = Literal["peer", "client", "router"]
_MODES: tuple[str, ...] = ("peer", "client", "router")
# What an unset session field of ZenohSettings means when no config file gives it.
SESSION_DEFAULTS: Mapping[str, Any] = {
    "mode": "peer",
    "connect": (),
    "listen": (),
    "multicast_scouting": False,
    "gossip_scouting": True,
    "reconnect_ms": (1000, 4000),
}
_SESSION_PATHS: Mapping[str, str] = {
    "mode": "mode",
    "connect": "connect/endpoints",
    "listen": "listen/endpoints",
    "multicast_scouting": "scouting/multicast/enabled",
    "gossip_scouting": "scouting/gossip/enabled",
    "reconnect_ms": "connect/retry",
}


@dataclass(frozen=True, kw_only=True)
class ZenohSettings:
    """A zenoh session's configuration as data.

    mode: zenoh session mode. connect / listen: endpoints such as ``tcp/127.0.0.1:7447``.
    multicast_scouting: discover peers by UDP multicast (off by default: explicit endpoints).
    gossip_scouting: learn further peers from the connected ones (zenoh's default, on).
    reconnect_ms: (first, longest) wait between attempts to (re)connect a connect endpoint, ms.
    config_file: a zenoh JSON5 configuration applied first; the fields that are set override
    it. A session field left None takes the file's value, or without a file ``SESSION_DEFAULTS``
    (peer, no endpoints, multicast off, gossip on, reconnect 1-4 s).
    tls / usrpwd: link security (None: plain TCP, no authentication).
    access_control_file: JSON5 file with zenoh's ``access_control`` object (None: no ACL).
    max_message_bytes: largest zenoh message accepted, bytes (None: zenoh's default, 1 GiB).
    shared_memory: accept and send zenoh shared-memory buffers (None: zenoh's default, on).
    shared_memory_pool_bytes: size of this session's own shared-memory pool, bytes (None:
    zenoh's default, 16 MiB); only with shared memory on.
    """

    mode: Mode | None = None
    connect: tuple[str, ...] | None = None
    listen: tuple[str, ...] | None = None
    multicast_scouting: bool | None = None
    gossip_scouting: bool | None = None
    reconnect_ms: tuple[int, int] | None = None
    config_file: Path | None = None
    tls: TlsSettings | None = None
    usrpwd: UserPassword | None = None
    access_control_file: Path | None = None
    max_message_bytes: int | None = None
    shared_memory: bool | None = None
    shared_memory_pool_bytes: int | None = None

    def __post_init__(self) -> None:
        if self.mode is not None and self.mode not in _MODES:
            raise ValueError(f"zenoh mode must be one of {_MODES}, got {self.mode!r}")
        for endpoint in (*(self.connect or ()), *(self.listen or ())):
            if "/" not in endpoint:
                raise ValueError(f"zenoh endpoint {endpoint!r} must look like 'tcp/HOST:PORT'")
        if self.reconnect_ms is not None:
            first, longest = self.reconnect_ms
            if not 0 < first <= longest:
                raise ValueError(
                    f"reconnect_ms must be 0 < first <= longest, got {self.reconnect_ms}"
                )
        if self.max_message_bytes is not None and self.max_message_bytes < 1024:
            raise ValueError(f"max_message_bytes must be >= 1024, got {self.max_message_bytes}")
        pool = self.shared_memory_pool_bytes
        if pool is not None and not 4096 <= pool <= 1 << 30:
            raise ValueError(f"shared_memory_pool_bytes must be 4096..{1 << 30}, got {pool}")
        if pool is not None and self.shared_memory is not True:
            raise ValueError("shared_memory_pool_bytes needs shared_memory = true")

    @classmethod
    def for_server(cls, listen: str = DEFAULT_ENDPOINT) -> ZenohSettings:
        """A peer that listens on ``listen`` (the edge server's default)."""
        return cls(mode="peer", listen=(listen,))

    @classmethod
    def for_client(cls, connect: str = DEFAULT_ENDPOINT) -> ZenohSettings:
        """A device's default: a peer that only connects to ``connect``.

        It listens nowhere and gossip is off, so it never opens a link past that endpoint (an
        emulated link in front of it sees every byte). Unlike zenoh's client mode, a peer
        starts without its server and reconnects on its own (every 250 ms, then at most 1 s
        apart) when the server comes (back).
        """
        return cls(mode="peer", connect=(connect,), gossip_scouting=False, reconnect_ms=(250, 1000))

    def to_zenoh_config(self) -> zenoh.Config:
        """The zenoh.Config these settings describe: the config file (or zenoh's defaults),
        then every session field that is set (without a file, unset ones take
        ``SESSION_DEFAULTS``), then the security entries."""
        config = zenoh.Config.from_file(self.config_file) if self.config_file else zenoh.Config()
        for path, value in self._session_entries().items():
            config.insert_json5(path, json.dumps(value))
        for path, value in self._security_entries().items():
            config.insert_json5(path, json.dumps(value))
        if self.access_control_file is not None:
            config.insert_json5("access_control", self.access_control_file.read_text("utf-8"))
        return config

    def _session_entries(self) -> dict[str, Any]:
        """zenoh config path -> value of each session field to apply."""
        entries: dict[str, Any] = {}
        for name, path in _SESSION_PATHS.items():
            value = getattr(self, name)
            if value is None and self.config_file is None:
                value = SESSION_DEFAULTS[name]
            if value is None:
                continue
            if name == "reconnect_ms":
                first, longest = value
                value = {"period_init_ms": first, "period_max_ms": longest,
                         "period_increase_factor": 2}  # fmt: skip
            entries[path] = list(value) if isinstance(value, tuple) else value
        return entries

    def _security_entries(self) -> dict[str, Any]:
        entries: dict[str, Any] = {}
        if self.tls is not None:
            entries |= self.tls.config_entries()
        if self.usrpwd is not None:
            entries |= self.usrpwd.config_entries()
        if self.max_message_bytes is not None:
            entries["transport/link/rx/max_message_size"] = self.max_message_bytes
        if self.shared_memory is not None:
            entries["transport/shared_memory/enabled"] = self.shared_memory
        if self.shared_memory_pool_bytes is not None:
            pool_path = "transport/shared_memory/transport_optimization/pool_size"
            entries[pool_path] = self.shared_memory_pool_bytes
        return entries


def tcp_host_port(endpoint: str) -> tuple[str, int]:
    """(host, port) of a ``tcp/HOST:PORT`` endpoint; ValueError for anything else."""
    proto, _, address = endpoint.partition("/")
    host, _, port = address.rpartition(":")
    if proto != "tcp" or not host or not port.isdigit():
        raise ValueError(f"expected a tcp/HOST:PORT endpoint, got {endpoint!r}")
    return host.strip("[]"), int(port)


def add_zenoh_arguments(parser: argparse.ArgumentParser) -> None:
    """Shared zenoh flags: --mode, --connect, --listen, --multicast-scouting, --zenoh-config."""
    group = parser.add_argument_group("zenoh")
    group.add_argument("--mode", choices=_MODES, help="zenoh session mode")
    group.add_argument("--connect", action="append", metavar="ENDPOINT", help="endpoint to connect")
    group.add_argument(
        "--listen", action="append", metavar="ENDPOINT", help="endpoint to listen on"
    )
    group.add_argument(
        "--multicast-scouting",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="discover peers by UDP multicast (default off)",
    )
    group.add_argument("--zenoh-config", type=Path, metavar="FILE", help="zenoh JSON5 config file")


def zenoh_settings_from_args(args: argparse.Namespace, base: ZenohSettings) -> ZenohSettings:
    """``base`` overridden by whatever zenoh flags were given on the command line.

    ``--zenoh-config FILE`` replaces ``base``'s session (mode, endpoints, scouting, reconnect:
    the file's values, not the entry point's defaults or the TOML's); ``base``'s security
    settings stay, and the other flags override the file."""
    if args.zenoh_config is not None:
        base = ZenohSettings(
            config_file=args.zenoh_config,
            tls=base.tls,
            usrpwd=base.usrpwd,
            access_control_file=base.access_control_file,
            max_message_bytes=base.max_message_bytes,
            shared_memory=base.shared_memory,
            shared_memory_pool_bytes=base.shared_memory_pool_bytes,
        )
    changes: dict[str, Any] = {}
    if args.mode is not None:
        changes["mode"] = args.mode
    if args.connect:
        changes["connect"] = tuple(args.connect)
    if args.listen:
        changes["listen"] = tuple(args.listen)
    if args.multicast_scouting is not None:
        changes["multicast_scouting"] = args.multicast_scouting
    return replace(base, **changes)


_LOOPBACK_HOSTS = ("localhost", "::1")


def _is_loopback(endpoint: str) -> bool:
    proto, _, address = endpoint.partition("/")
    if proto.startswith("unix"):
        return True  # a socket file: reachable from this host only
    host = address.split("#", 1)[0].rpartition(":")[0].strip("[]")
    return host in _LOOPBACK_HOSTS or host.startswith("127.")


def exposure_warning(settings: ZenohSettings) -> str | None:
    """A warning when a session with ``settings`` listens beyond loopback without TLS or without
    an access control list (None when it does not, or has both).

    The endpoints are the effective ones (a config file's, or zenoh's own default for a peer that
    names none: every address, a random port).
    """
    config = settings.to_zenoh_config()
    listen = json.loads(config.get_json("listen/endpoints"))
    if isinstance(listen, dict):  # zenoh's per-mode default
        mode = json.loads(config.get_json("mode")) or "peer"
        listen = listen.get(mode, [])
    exposed = [endpoint for endpoint in listen or () if not _is_loopback(endpoint)]
    if not exposed:
        return None
    tls = all(endpoint.startswith(("tls/", "quic/")) for endpoint in exposed)
    acl = bool(json.loads(config.get_json("access_control/enabled")))
    missing = [name for name, present in (("TLS", tls), ("an access control list", acl))
               if not present]  # fmt: skip
    if not missing:
        return None
    return (
        f"listening on {', '.join(exposed)} without {' or '.join(missing)}: any host that reaches "
        "it may pose as a device (see deploy/secure for the recommended configuration)"
    )
