"""Security of edgeIS links: TLS / mTLS and user-password settings, access control, certificates.

``links`` (TlsSettings, UserPassword: zenoh config entries), ``acl`` (the edge server's zenoh
access control), ``certs`` (a small CA for tests and site bootstrap; needs ``cryptography``,
imported only when used). The README's "Security" section explains the deployment.
"""

from edgeis.security.acl import (
    Subject,
    device_subjects,
    router_access_control,
    server_access_control,
)
from edgeis.security.links import TlsSettings, UserPassword

__all__ = [
    "Subject",
    "TlsSettings",
    "UserPassword",
    "device_subjects",
    "router_access_control",
    "server_access_control",
]
