"""Authenticated, encrypted zenoh links: TLS / mutual TLS and user-password, as config entries.

Pure data: each builder gives ``{zenoh config path: JSON value}`` entries that
``edgeis.transport.ZenohSettings.to_zenoh_config`` inserts (zenoh 1.x key names, checked against
zenoh 1.10.2 by ``tests/test_security_tls.py``)::

    transport/link/tls      root_ca_certificate, listen_private_key, listen_certificate,
                            enable_mtls, connect_private_key, connect_certificate,
                            verify_name_on_connect
    transport/link/protocols  ["tls"] when only TLS links are allowed
    transport/auth/usrpwd   user, password, dictionary_file

TLS endpoints are written ``tls/HOST:PORT``. With ``mutual`` the listening side asks every peer
for a certificate signed by ``root_ca`` (and zenoh access control can then match its common
name); without it, only the server is authenticated. User-password authentication works over
TCP or TLS; zenoh's exchange does not send the password itself, but only TLS encrypts the link.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True, kw_only=True)
class TlsSettings:
    """PEM files of one node's TLS identity.

    root_ca: the CA that signed the peers' certificates (a device: the server's CA).
    certificate / private_key: this node's own (needed to listen, and to connect with mutual TLS).
    mutual: listening side requires peer certificates (mTLS). verify_name: a connecting side checks
    the server certificate's names against the host it dials. only: refuse non-TLS links.
    """

    root_ca: Path
    certificate: Path | None = None
    private_key: Path | None = None
    mutual: bool = True
    verify_name: bool = True
    only: bool = True

    def __post_init__(self) -> None:
        if (self.certificate is None) != (self.private_key is None):
            raise ValueError("tls: give both certificate and private_key, or neither")

    def config_entries(self) -> dict[str, Any]:
        """zenoh config entries (the same files serve listening and connecting links)."""
        tls: dict[str, Any] = {
            "root_ca_certificate": str(self.root_ca),
            "enable_mtls": self.mutual,
            "verify_name_on_connect": self.verify_name,
        }
        if self.certificate is not None and self.private_key is not None:
            tls |= {
                "listen_certificate": str(self.certificate),
                "listen_private_key": str(self.private_key),
                "connect_certificate": str(self.certificate),
                "connect_private_key": str(self.private_key),
            }
        entries: dict[str, Any] = {"transport/link/tls": tls}
        if self.only:
            entries["transport/link/protocols"] = ["tls"]
        return entries


@dataclass(frozen=True, kw_only=True)
class UserPassword:
    """zenoh user-password authentication.

    user + password_file: this node's credentials when it connects (the file holds the password,
    one line, so it stays out of TOML files and process listings).
    dictionary_file: on the listening side, lines ``user:password`` of those it admits.
    """

    user: str | None = None
    password_file: Path | None = None
    dictionary_file: Path | None = None

    def __post_init__(self) -> None:
        if (self.user is None) != (self.password_file is None):
            raise ValueError("usrpwd: give both user and password_file, or neither")
        if self.user is None and self.dictionary_file is None:
            raise ValueError("usrpwd: give user and password_file, or dictionary_file, or all")
        if self.user is not None and ":" in self.user:
            raise ValueError("usrpwd: a user name cannot contain ':'")

    def config_entries(self) -> dict[str, Any]:
        """zenoh config entries; reads the password file (OSError if it cannot)."""
        password = None
        if self.password_file is not None:
            password = self.password_file.read_text(encoding="utf-8").strip()
            if not password:
                raise ValueError(f"usrpwd: {self.password_file} is empty")
        return {
            "transport/auth/usrpwd": {
                "user": self.user,
                "password": password,
                "dictionary_file": str(self.dictionary_file) if self.dictionary_file else None,
            }
        }
