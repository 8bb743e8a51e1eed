"""A small certificate authority for zenoh TLS: one CA, a server certificate, device certificates.

For tests and for bootstrapping a site; a production fleet would rather use its own PKI (the
files are plain PEM either way). Keys are ECDSA P-256, certificates X.509 v3 signed with SHA-256,
which rustls (zenoh's TLS stack) accepts. The certificate's common name is the identity zenoh's
access control matches (``cert_common_names``), so a device certificate's CN is its client id.

    python -m edgeis.security certs --out /etc/edgeis/tls --server edge-0 --host 10.0.0.5 \
        --device cam-1 --device cam-2

writes ``ca.pem`` (and ``ca.key``, keep it offline), ``edge-0.pem`` / ``edge-0.key`` and one pair
per device. Needs the ``cryptography`` package (``pip install 'edgeis[security]'``).
"""

from __future__ import annotations

import datetime as dt
import ipaddress
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from edgeis.protocol.keys import NAME_RULE, is_valid_name
from edgeis.runtime import CommandParser

DEFAULT_DAYS = 365
_CA_KEY_USAGE = x509.KeyUsage(
    digital_signature=True,
    content_commitment=False,
    key_encipherment=False,
    data_encipherment=False,
    key_agreement=False,
    key_cert_sign=True,
    crl_sign=True,
    encipher_only=False,
    decipher_only=False,
)


@dataclass(frozen=True)
class Issued:
    """A certificate and its private key, as PEM files on disk."""

    certificate: Path
    private_key: Path


@dataclass(frozen=True)
class _Authority:
    key: ec.EllipticCurvePrivateKey
    cert: x509.Certificate


def _name(common_name: str) -> x509.Name:
    return x509.Name(
        [
            x509.NameAttribute(NameOID.ORGANIZATION_NAME, "edgeIS"),
            x509.NameAttribute(NameOID.COMMON_NAME, common_name),
        ]
    )


def _write_key(key: ec.EllipticCurvePrivateKey, path: Path) -> None:
    pem = key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )
    path.touch(mode=0o600, exist_ok=True)
    path.chmod(0o600)
    path.write_bytes(pem)


def _write_cert(cert: x509.Certificate, path: Path) -> None:
    path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))


def _validity(days: int) -> tuple[dt.datetime, dt.datetime]:
    now = dt.datetime.now(dt.UTC)
    return now - dt.timedelta(minutes=5), now + dt.timedelta(days=days)


class CertificateAuthority:
    """A CA kept in ``directory`` (``ca.pem``, ``ca.key``), created on first use."""

    def __init__(self, directory: Path, *, common_name: str = "edgeIS CA", days: int = 3650):
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.certificate = self.directory / "ca.pem"
        self.private_key = self.directory / "ca.key"
        self._ca = self._load() if self.certificate.exists() else self._create(common_name, days)

    def _load(self) -> _Authority:
        key = serialization.load_pem_private_key(self.private_key.read_bytes(), password=None)
        if not isinstance(key, ec.EllipticCurvePrivateKey):
            raise ValueError(f"{self.private_key} is not an EC private key")
        return _Authority(key, x509.load_pem_x509_certificate(self.certificate.read_bytes()))

    def _create(self, common_name: str, days: int) -> _Authority:
        key = ec.generate_private_key(ec.SECP256R1())
        not_before, not_after = _validity(days)
        cert = (
            x509.CertificateBuilder()
            .subject_name(_name(common_name))
            .issuer_name(_name(common_name))
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(not_before)
            .not_valid_after(not_after)
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(_CA_KEY_USAGE, critical=True)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), False)
            .sign(key, hashes.SHA256())
        )
        _write_key(key, self.private_key)
        _write_cert(cert, self.certificate)
        return _Authority(key, cert)

    def issue(
        self,
        common_name: str,
        *,
        hosts: Sequence[str] = (),
        server: bool = False,
        days: int = DEFAULT_DAYS,
        replace: bool = False,
    ) -> Issued:
        """Sign a leaf certificate for ``common_name`` and write ``<cn>.pem`` / ``<cn>.key``.

        hosts: DNS names or IP addresses peers dial this node by (a server's subject alternative
        names; rustls checks them). server: usable as a TLS server (else as a TLS client only).
        replace: write over an earlier certificate and key of that name (a key rotation).
        ValueError for a name that is not a client or server id, that starts with a dot or
        names the CA's own files, or (without ``replace``) whose files exist.
        """
        if not is_valid_name(common_name) or common_name.startswith(".") or common_name == "ca":
            raise ValueError(
                f"certificate name {common_name!r}: give a client or server id ({NAME_RULE}),"
                " not starting with a dot and not 'ca'"
            )
        issued = Issued(
            self.directory / f"{common_name}.pem", self.directory / f"{common_name}.key"
        )
        existing = [path for path in (issued.certificate, issued.private_key) if path.exists()]
        if existing and not replace:
            raise ValueError(
                f"{existing[0]} exists; pass --replace to issue {common_name!r} anew (rotation)"
            )
        key = ec.generate_private_key(ec.SECP256R1())
        not_before, not_after = _validity(days)
        usages = [ExtendedKeyUsageOID.CLIENT_AUTH]
        if server:
            usages.insert(0, ExtendedKeyUsageOID.SERVER_AUTH)
        names: list[x509.GeneralName] = [x509.DNSName(common_name)]
        for host in hosts:
            try:
                names.append(x509.IPAddress(ipaddress.ip_address(host)))
            except ValueError:
                names.append(x509.DNSName(host))
        ca_key = self._ca.key.public_key()
        cert = (
            x509.CertificateBuilder()
            .subject_name(_name(common_name))
            .issuer_name(self._ca.cert.subject)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(not_before)
            .not_valid_after(not_after)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.ExtendedKeyUsage(usages), critical=False)
            .add_extension(x509.SubjectAlternativeName(names), critical=False)
            .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key), False)
            .sign(self._ca.key, hashes.SHA256())
        )
        _write_key(key, issued.private_key)
        _write_cert(cert, issued.certificate)
        return issued


def main(argv: Sequence[str] | None = None) -> int:
    """Create (or reuse) the CA in ``--out`` and issue the named certificates."""
    parser = CommandParser(prog="python -m edgeis.security certs", description=__doc__)
    parser.add_argument("--out", type=Path, required=True, help="directory for the PEM files")
    parser.add_argument("--server", action="append", default=[], help="server CN (its id)")
    parser.add_argument(
        "--host", action="append", default=[], help="name or IP devices dial the server by"
    )
    parser.add_argument("--device", action="append", default=[], help="device CN (client id)")
    parser.add_argument("--days", type=int, default=DEFAULT_DAYS, help="leaf validity, days")
    parser.add_argument(
        "--replace", action="store_true", help="issue names that already have files anew"
    )
    args = parser.parse_args(argv)
    authority = CertificateAuthority(args.out)
    print(f"CA          {authority.certificate}")
    try:
        for name in args.server:
            issued = authority.issue(
                name, hosts=args.host, server=True, days=args.days, replace=args.replace
            )
            print(f"server      {issued.certificate} {issued.private_key}")
        for name in args.device:
            issued = authority.issue(name, days=args.days, replace=args.replace)
            print(f"device      {issued.certificate} {issued.private_key}")
    except ValueError as error:
        parser.error(str(error))
    return 0
