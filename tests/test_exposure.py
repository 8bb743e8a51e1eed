"""Shared-memory settings and the warning of a server exposed without TLS or ACL."""

from __future__ import annotations

import json
import logging

import pytest

from edgeis.configfile import config_from_mapping
from edgeis.server.config import ServerConfig
from edgeis.server.service import SegmentationServer
from edgeis.transport import ZenohSettings
from edgeis.transport.settings import exposure_warning
from tests.helpers import CornerSquareSegmenter, free_endpoint


def test_shared_memory_settings_become_zenoh_entries():
    on = config_from_mapping(
        ZenohSettings, {"shared_memory": True, "shared_memory_pool_bytes": 1 << 20}
    )
    config = json.loads(on.to_zenoh_config().get_json("transport/shared_memory"))
    assert config["enabled"] is True
    assert config["transport_optimization"]["pool_size"] == 1 << 20
    off = ZenohSettings(shared_memory=False).to_zenoh_config()
    assert json.loads(off.get_json("transport/shared_memory/enabled")) is False
    with pytest.raises(ValueError, match="needs shared_memory = true"):
        ZenohSettings(shared_memory_pool_bytes=1 << 20)
    with pytest.raises(ValueError, match="shared_memory_pool_bytes must be"):
        ZenohSettings(shared_memory=True, shared_memory_pool_bytes=10)


def test_exposure_warning_names_what_is_missing(tmp_path):
    acl = tmp_path / "acl.json5"
    acl.write_text(json.dumps({"enabled": True, "default_permission": "deny"}))
    assert exposure_warning(ZenohSettings.for_server("tcp/127.0.0.1:7447")) is None
    assert exposure_warning(ZenohSettings.for_server("tcp/[::1]:7447")) is None
    plain = exposure_warning(ZenohSettings.for_server("tcp/0.0.0.0:7447"))
    assert plain is not None and "without TLS or an access control list" in plain
    with_acl = ZenohSettings(listen=("tcp/10.0.0.5:7447",), access_control_file=acl)
    assert "without TLS:" in (exposure_warning(with_acl) or "")
    from tests.test_security_tls import Pki  # a CA and a server certificate

    pki = Pki(tmp_path / "pki")
    secure = ZenohSettings(
        listen=("tls/0.0.0.0:7447",), tls=pki.tls(pki.server), access_control_file=acl
    )
    assert exposure_warning(secure) is None


async def test_the_server_warns_at_start_when_exposed_and_is_quiet_on_loopback(caplog):
    caplog.set_level(logging.WARNING, logger="edgeis.server.service")
    for host, expect in (("127.0.0.1", False), ("0.0.0.0", True)):
        port = free_endpoint().rsplit(":", 1)[1]
        config = ServerConfig(zenoh=ZenohSettings.for_server(f"tcp/{host}:{port}"))
        async with SegmentationServer(config, CornerSquareSegmenter()):
            pass
        warned = [r for r in caplog.records if "without TLS" in r.getMessage()]
        assert bool(warned) == expect, host
        caplog.clear()
