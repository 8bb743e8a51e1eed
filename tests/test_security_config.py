"""Security settings as data: TOML tables, zenoh config entries, the shipped deploy/secure files."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from edgeis.client.config import load_client_config
from edgeis.configfile import config_from_mapping
from edgeis.security import (
    Subject,
    TlsSettings,
    UserPassword,
    device_subjects,
    server_access_control,
)
from edgeis.security.acl import DEVICE_RULES
from edgeis.security.acl import main as acl_main
from edgeis.server.config import load_server_config, server_config_from_mapping
from edgeis.transport import ZenohSettings

DEPLOY = Path(__file__).resolve().parents[1] / "deploy"


def test_tls_and_usrpwd_tables_become_zenoh_entries(tmp_path):
    (tmp_path / "pw").write_text("s3cret\n")
    settings = config_from_mapping(
        ZenohSettings,
        {
            "listen": ["tls/0.0.0.0:7447"],
            "max_message_bytes": 1 << 20,
            "tls": {"root_ca": "/ca.pem", "certificate": "/s.pem", "private_key": "/s.key"},
            "usrpwd": {"user": "edge", "password_file": str(tmp_path / "pw")},
        },
    )
    config = settings.to_zenoh_config()
    tls = json.loads(config.get_json("transport/link/tls"))
    assert tls["root_ca_certificate"] == "/ca.pem" and tls["enable_mtls"] is True
    assert tls["listen_certificate"] == "/s.pem" and tls["connect_private_key"] == "/s.key"
    assert json.loads(config.get_json("transport/link/protocols")) == ["tls"]
    assert json.loads(config.get_json("transport/link/rx/max_message_size")) == 1 << 20
    usrpwd = json.loads(config.get_json("transport/auth/usrpwd"))
    assert usrpwd["user"] == "edge" and usrpwd["password"] == "s3cret"


def test_bad_security_settings_are_refused_with_their_names(tmp_path):
    with pytest.raises(ValueError, match="both certificate and private_key"):
        TlsSettings(root_ca=Path("/ca"), certificate=Path("/c"))
    with pytest.raises(ValueError, match=r"^\[zenoh\.tls\] unknown key\(s\) cert; known: root_ca"):
        server_config_from_mapping({"zenoh": {"tls": {"root_ca": "/ca", "cert": "/c"}}})
    with pytest.raises(ValueError, match=r"^\[zenoh\.tls\] needs root_ca$"):
        server_config_from_mapping({"zenoh": {"tls": {}}})
    with pytest.raises(ValueError, match="both user and password_file"):
        UserPassword(user="x")
    with pytest.raises(ValueError, match="cannot contain ':'"):
        UserPassword(user="a:b", password_file=Path("/p"))
    (tmp_path / "empty").write_text("\n")
    with pytest.raises(ValueError, match="is empty"):
        UserPassword(user="a", password_file=tmp_path / "empty").config_entries()
    with pytest.raises(ValueError, match="max_message_bytes"):
        ZenohSettings(max_message_bytes=10)
    with pytest.raises(ValueError, match="rate_limit_per_s"):
        server_config_from_mapping({"rate_limit_per_s": -1})
    assert server_config_from_mapping({"rate_limit_per_s": 0}).rate_limit_per_s is None


def test_acl_denies_by_default_and_names_only_edgeis_keys():
    acl = server_access_control([Subject(id="devices", cert_common_names=("cam-1",))])
    assert acl["enabled"] and acl["default_permission"] == "deny"
    assert all(rule["permission"] == "allow" for rule in acl["rules"])
    keys = {key for rule in acl["rules"] for key in rule["key_exprs"]}
    prefixes = ("edgeis/v1/alive/", "edgeis/v1/stats/", "edgeis/v2/")
    assert all(key.startswith(prefixes) for key in keys)
    ingress = {m for rule in acl["rules"] if rule["flows"] == ["ingress"] for m in rule["messages"]}
    assert ingress == {
        "query", "declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"
    }  # fmt: skip  # never put, declare_queryable or liveliness_token from a device
    assert not any(rule["messages"] == ["query"] for rule in DEVICE_RULES)  # no shared query rule
    with pytest.raises(ValueError, match="at least one"):
        server_access_control([])


def test_each_device_may_query_only_the_keys_of_its_own_client_id():
    acl = server_access_control(device_subjects(["cam-1", "cam-2"], usernames=["cam-3"]))
    queries = {
        policy["subjects"][0]: rule["key_exprs"]
        for policy in acl["policies"]
        for rule in acl["rules"]
        if rule["id"] in policy["rules"] and rule["messages"] == ["query"]
    }
    assert queries == {
        "cn-cam-1": ["edgeis/v2/srv/*/cam-1/edgeis.Segmentation/*"],
        "cn-cam-2": ["edgeis/v2/srv/*/cam-2/edgeis.Segmentation/*"],
        "user-cam-3": ["edgeis/v2/srv/*/cam-3/edgeis.Segmentation/*"],
    }  # and no v1 request key: it carries no client id to bind
    with pytest.raises(ValueError, match="client_id"):
        device_subjects(["cam/1"])


def test_shipped_acl_is_what_the_builder_writes(capsys):
    acl_main(["--cn", "cam-1", "--cn", "cam-2"])
    built = json.loads(capsys.readouterr().out)
    shipped = (DEPLOY / "secure" / "acl.json5").read_text()
    body = "\n".join(line for line in shipped.splitlines() if not line.startswith("//"))
    assert json.loads(body) == built


def test_shipped_secure_configs_load():
    server = load_server_config(DEPLOY / "secure" / "server.toml")
    assert server.zenoh.tls is not None and server.zenoh.tls.mutual and server.zenoh.tls.only
    assert server.zenoh.listen == ("tls/0.0.0.0:7447",)
    assert server.allowed_source_refs == () and server.metrics_port == 9464
    assert server.rate_limit_per_s == 40.0 and server.max_request_bytes == 2 * 1024 * 1024
    assert server.zenoh.shared_memory is False and server.zenoh.access_control_file is not None
    assert server.max_pending_per_client == 32 and server.decode_deadline_ms == 250.0
    acl = dataclasses.replace(server.zenoh, access_control_file=DEPLOY / "secure" / "acl.json5")
    config = acl.to_zenoh_config()
    assert json.loads(config.get_json("access_control"))["default_permission"] == "deny"
    client = load_client_config(DEPLOY / "secure" / "client.toml")
    assert client.zenoh.tls is not None and client.zenoh.tls.certificate is not None
    assert client.zenoh.connect[0].startswith("tls/") and client.client_id == "cam-1"


def test_certificate_tool_writes_a_ca_and_leaves(tmp_path, capsys):
    x509 = pytest.importorskip("cryptography.x509")
    from edgeis.security.certs import main as certs_main

    certs_main(["--out", str(tmp_path), "--server", "edge-0", "--host", "10.0.0.5",
                "--device", "cam-1"])  # fmt: skip
    assert "edge-0.pem" in capsys.readouterr().out
    server = x509.load_pem_x509_certificate((tmp_path / "edge-0.pem").read_bytes())
    device = x509.load_pem_x509_certificate((tmp_path / "cam-1.pem").read_bytes())
    names = server.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert "10.0.0.5" in [str(ip) for ip in names.get_values_for_type(x509.IPAddress)]
    cn = device.subject.get_attributes_for_oid(x509.oid.NameOID.COMMON_NAME)[0].value
    assert cn == "cam-1"
    assert (tmp_path / "cam-1.key").stat().st_mode & 0o777 == 0o600
    ca_before = (tmp_path / "ca.pem").read_bytes()
    certs_main(["--out", str(tmp_path), "--device", "cam-2"])  # the CA is reused
    assert (tmp_path / "ca.pem").read_bytes() == ca_before


def test_certificate_names_cannot_escape_the_folder_or_overwrite_the_ca(tmp_path):
    from edgeis.security.certs import CertificateAuthority

    authority = CertificateAuthority(tmp_path / "pki")
    ca_key = (tmp_path / "pki" / "ca.key").read_bytes()
    for bad in ("ca", "../outside", ".hidden", "a/b", ""):
        with pytest.raises(ValueError, match="certificate name"):
            authority.issue(bad)
    assert (tmp_path / "pki" / "ca.key").read_bytes() == ca_key
    first = authority.issue("cam-1")
    key = first.private_key.read_bytes()
    with pytest.raises(ValueError, match="--replace"):
        authority.issue("cam-1")
    assert first.private_key.read_bytes() == key  # nothing written over
    assert authority.issue("cam-1", replace=True).private_key.read_bytes() != key
