"""Encrypted and authenticated links: mutual TLS, user-password, and the server's access control.

Certificates come from ``edgeis.security.certs`` (one CA per test session, plus a rogue CA). The
server is the real ``SegmentationServer``; devices are zenoh sessions with ``EdgeStub``. A
recording TCP relay between device and server shows what an eavesdropper on the link would read.
"""

from __future__ import annotations

import asyncio
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from edgeis.client.edge import EdgeStub
from edgeis.encoding.still import StillEncoder
from edgeis.protocol import (
    METHOD_INFER,
    SERVICE_SEGMENTATION,
    Hello,
    InferRequest,
    StatusCode,
    client_query_key,
    decode_reply,
    encode_request,
    server_query_key,
)
from edgeis.security import (
    Subject,
    TlsSettings,
    UserPassword,
    device_subjects,
    router_access_control,
    server_access_control,
)
from edgeis.server.config import ServerConfig
from edgeis.server.service import SegmentationServer
from edgeis.transport import AsyncZenoh, NoResponder, RequestTimeout, TransportError, ZenohSettings
from edgeis.transport.settings import tcp_host_port
from tests.helpers import CornerSquareSegmenter, free_endpoint

pytest.importorskip("cryptography")
from edgeis.security.certs import CertificateAuthority, Issued

SERVER = "edge-s"
MARKER = "plain-text-marker-7f3a"  # travels in every request's source_ref


class Pki:
    """A CA with a server certificate (for 127.0.0.1) and device certificates."""

    def __init__(self, root: Path) -> None:
        self.ca = CertificateAuthority(root / "ca")
        self.server = self.ca.issue(SERVER, hosts=["127.0.0.1", "localhost"], server=True)
        self.devices = {cn: self.ca.issue(cn) for cn in ("cam-1", "cam-2")}
        self.rogue = CertificateAuthority(root / "rogue").issue("cam-1")

    def tls(self, issued: Issued | None, *, mutual: bool = True) -> TlsSettings:
        return TlsSettings(
            root_ca=self.ca.certificate,
            certificate=issued.certificate if issued else None,
            private_key=issued.private_key if issued else None,
            mutual=mutual,
        )


@pytest.fixture(scope="session")
def pki(tmp_path_factory) -> Pki:
    return Pki(tmp_path_factory.mktemp("pki"))


def tls_endpoint() -> str:
    return free_endpoint().replace("tcp/", "tls/")


async def serve(zenoh: ZenohSettings) -> SegmentationServer:
    server = SegmentationServer(
        ServerConfig(server_id=SERVER, zenoh=zenoh, rate_limit_per_s=None), CornerSquareSegmenter()
    )
    await server.start()
    return server


def device(connect: str, **security) -> ZenohSettings:
    return ZenohSettings(mode="peer", connect=(connect,), gossip_scouting=False, **security)


async def infer_once(settings: ZenohSettings, client_id: str = "cam-1", timeout_s: float = 3.0):
    """Hello + one Infer over a fresh session; the InferReply, or the transport error."""
    async with await AsyncZenoh.open(settings) as session:
        await asyncio.sleep(0.5)
        stub = EdgeStub(session, timeout_s=timeout_s)
        image = StillEncoder(codec="png").encode(np.zeros((24, 32, 3), np.uint8))
        try:
            await stub.hello(
                SERVER, Hello(client_id=client_id, fx=1, fy=1, cx=0, cy=0, width=32, height=24,
                              fps=30),
            )  # fmt: skip
            request = InferRequest(
                client_id=client_id, frame_id=1, capture_time_s=0.0, image=image, source_ref=MARKER
            )
            return (await stub.infer(SERVER, request)).reply
        except TransportError as error:
            return error


class RecordingRelay:
    """A TCP relay that keeps every byte it forwards (an eavesdropper on the link)."""

    def __init__(self, target: str) -> None:
        self.target = tcp_host_port(target.replace("tls/", "tcp/"))
        self.seen = bytearray()
        self._server: asyncio.Server | None = None

    async def __aenter__(self) -> RecordingRelay:
        self._server = await asyncio.start_server(self._relay, "127.0.0.1", 0)
        return self

    async def __aexit__(self, *exc_info: object) -> None:
        assert self._server is not None
        self._server.close()

    def endpoint(self, proto: str) -> str:
        assert self._server is not None
        return f"{proto}/127.0.0.1:{self._server.sockets[0].getsockname()[1]}"

    async def _relay(self, reader, writer) -> None:
        up_reader, up_writer = await asyncio.open_connection(*self.target)

        async def pipe(src, dst) -> None:
            try:
                while data := await src.read(65536):
                    self.seen += data
                    dst.write(data)
                    await dst.drain()
            except ConnectionError:
                pass
            finally:
                dst.close()

        await asyncio.gather(pipe(reader, up_writer), pipe(up_reader, writer))


async def test_mutual_tls_serves_devices_and_hides_the_traffic(pki):
    endpoint = tls_endpoint()
    server = await serve(ZenohSettings(listen=(endpoint,), tls=pki.tls(pki.server)))
    try:
        async with RecordingRelay(endpoint) as relay:
            reply = await infer_once(
                device(relay.endpoint("tls"), tls=pki.tls(pki.devices["cam-1"]))
            )
        assert not isinstance(reply, Exception), reply
        assert reply.instances and reply.server_id == SERVER
        assert len(relay.seen) > 1000 and MARKER.encode() not in relay.seen  # ciphertext only
    finally:
        await server.close()


async def test_plain_tcp_shows_everything_to_an_eavesdropper():
    endpoint = free_endpoint()
    server = await serve(ZenohSettings.for_server(endpoint))
    try:
        async with RecordingRelay(endpoint) as relay:
            reply = await infer_once(device(relay.endpoint("tcp")))
        assert not isinstance(reply, Exception), reply
        assert MARKER.encode() in relay.seen  # the control: without TLS the request is readable
    finally:
        await server.close()


@pytest.mark.parametrize("who", ["no certificate", "rogue CA", "plain tcp"])
async def test_mutual_tls_refuses_devices_without_a_valid_certificate(pki, who):
    endpoint = tls_endpoint()
    server = await serve(ZenohSettings(listen=(endpoint,), tls=pki.tls(pki.server)))
    settings = {
        "no certificate": device(endpoint, tls=pki.tls(None)),
        "rogue CA": device(endpoint, tls=pki.tls(pki.rogue)),
        "plain tcp": device(endpoint.replace("tls/", "tcp/")),
    }[who]
    try:
        outcome = await infer_once(settings, timeout_s=1.0)
        assert isinstance(outcome, NoResponder | RequestTimeout), outcome
        assert not server.replies_by_status  # nothing reached the service
    finally:
        await server.close()


async def test_user_password_authentication(tmp_path):
    (tmp_path / "users").write_text("cam-1:right-password\n")
    (tmp_path / "good").write_text("right-password\n")
    (tmp_path / "bad").write_text("wrong-password\n")
    endpoint = free_endpoint()
    server = await serve(
        ZenohSettings(listen=(endpoint,), usrpwd=UserPassword(dictionary_file=tmp_path / "users"))
    )
    try:
        good = UserPassword(user="cam-1", password_file=tmp_path / "good")
        bad = UserPassword(user="cam-1", password_file=tmp_path / "bad")
        assert not isinstance(await infer_once(device(endpoint, usrpwd=good)), Exception)
        refused = await infer_once(device(endpoint, usrpwd=bad), timeout_s=1.0)
        assert isinstance(refused, NoResponder | RequestTimeout)
        anonymous = await infer_once(device(endpoint), timeout_s=1.0)
        assert isinstance(anonymous, NoResponder | RequestTimeout)
    finally:
        await server.close()


class Intruder:
    """An authenticated device that tries to act as a server: queryable, fake Stats, token."""

    def __init__(self, session: AsyncZenoh) -> None:
        session.serve("edgeis/v1/srv/evil/edgeis.Segmentation/*", lambda q: q.reply(b"evil"))
        session.declare_liveliness("edgeis/v1/alive/evil")
        self.session = session

    def publish_fake_stats(self) -> None:
        self.session.publish(f"edgeis/v1/stats/{SERVER}", b"fake stats")


async def what_the_server_sees(server_session: AsyncZenoh, intruder: Intruder) -> dict:
    """Whether the intruder's queryable, Stats and token reached the server's session."""
    stats: list[bytes] = []
    alive: list[str] = []
    fake = b"fake stats"  # the server publishes its real Stats there too: count only the fake
    server_session.subscribe(f"edgeis/v1/stats/{SERVER}", lambda key, data: stats.append(data))
    server_session.watch_liveliness("edgeis/v1/alive/*", lambda key, up: alive.append(key))
    await asyncio.sleep(0.5)  # the subscriptions reach the intruder
    for _ in range(5):
        intruder.publish_fake_stats()
        await asyncio.sleep(0.1)
    try:
        evil = await server_session.request(
            "edgeis/v1/srv/evil/edgeis.Segmentation/Infer", b"", timeout_s=1.0
        )
    except TransportError:
        evil = None
    return {"queryable": evil, "stats": [s for s in stats if s == fake][:1], "alive": sorted(alive)}


@pytest.mark.parametrize("acl", [True, False], ids=["with ACL", "without ACL (control)"])
async def test_access_control_lets_devices_only_ask_and_hear(pki, tmp_path, acl):
    endpoint = tls_endpoint()
    acl_file = None
    if acl:
        acl_file = tmp_path / "acl.json5"
        acl_file.write_text(json.dumps(server_access_control(device_subjects(["cam-1"]))))
    server = await serve(
        ZenohSettings(listen=(endpoint,), tls=pki.tls(pki.server), access_control_file=acl_file)
    )
    try:
        assert not isinstance(
            await infer_once(device(endpoint, tls=pki.tls(pki.devices["cam-1"]))), Exception
        )
        settings = device(endpoint, tls=pki.tls(pki.devices["cam-1"]))
        async with await AsyncZenoh.open(settings) as session:
            intruder = Intruder(session)
            await asyncio.sleep(0.5)
            seen = await what_the_server_sees(server._transport, intruder)
        unknown = await infer_once(
            device(endpoint, tls=pki.tls(pki.devices["cam-2"])), "cam-2", timeout_s=1.0
        )
    finally:
        await server.close()
    if acl:
        assert seen == {"queryable": None, "stats": [], "alive": [f"edgeis/v1/alive/{SERVER}"]}
        assert isinstance(unknown, NoResponder | RequestTimeout)  # cam-2 is not in the ACL
    else:  # without the ACL the same device impersonates a server
        assert seen["queryable"] == b"evil" and seen["stats"] == [b"fake stats"]
        assert "edgeis/v1/alive/evil" in seen["alive"]
        assert not isinstance(unknown, Exception)


class Spy:
    """What an honest device hears: liveliness keys, Stats payloads; and what the evil one got."""

    def __init__(self, session: AsyncZenoh) -> None:
        self.alive: list[str] = []
        self.stats: list[bytes] = []
        session.watch_liveliness("edgeis/v1/alive/*", lambda key, up: self.alive.append(key))
        session.subscribe("edgeis/v1/stats/*", lambda key, data: self.stats.append(data))


@pytest.mark.parametrize("acl", [True, False], ids=["with ACL", "without ACL (control)"])
async def test_a_site_router_keeps_devices_from_posing_as_servers(pki, tmp_path, acl):
    router_endpoint = tls_endpoint()
    router_cert = pki.ca.issue("router", hosts=["127.0.0.1"], server=True, replace=True)
    acl_file = None
    if acl:
        acl_file = tmp_path / "router-acl.json5"
        devices = device_subjects(["cam-1", "cam-2"])
        servers = [Subject(id="servers", cert_common_names=(SERVER,))]
        acl_file.write_text(json.dumps(router_access_control(devices, servers)))
    router = await AsyncZenoh.open(
        ZenohSettings(
            mode="router", listen=(router_endpoint,), tls=pki.tls(router_cert),
            access_control_file=acl_file,
        )
    )  # fmt: skip
    server = await serve(
        ZenohSettings(mode="client", connect=(router_endpoint,), tls=pki.tls(pki.server))
    )
    intercepted: list[str] = []
    try:
        # a hostile device picks its own zenoh mode: as a client, the router relays for it
        evil_settings = device(router_endpoint, tls=pki.tls(pki.devices["cam-2"]))
        evil = await AsyncZenoh.open(dataclasses.replace(evil_settings, mode="client"))
        evil.serve(
            f"edgeis/v1/srv/{SERVER}/edgeis.Segmentation/*",
            lambda query: (intercepted.append(query.key), query.reply(b"evil")),
        )
        evil.declare_liveliness("edgeis/v1/alive/evil")
        honest = await AsyncZenoh.open(device(router_endpoint, tls=pki.tls(pki.devices["cam-1"])))
        spy = Spy(honest)
        await asyncio.sleep(1.0)
        for _ in range(5):
            evil.publish(f"edgeis/v1/stats/{SERVER}", b"fake stats")
            await asyncio.sleep(0.1)
        reply = await infer_once(device(router_endpoint, tls=pki.tls(pki.devices["cam-1"])))
        await asyncio.sleep(0.3)
        await honest.close()
        await evil.close()
    finally:
        await server.close()
        await router.close()
    assert f"edgeis/v1/alive/{SERVER}" in spy.alive
    if acl:
        assert not isinstance(reply, Exception) and reply.server_id == SERVER
        assert "edgeis/v1/alive/evil" not in spy.alive and b"fake stats" not in spy.stats
        assert intercepted == []  # the evil queryable never reached anyone
    else:  # without the ACL another device can pose as the server
        assert "edgeis/v1/alive/evil" in spy.alive and b"fake stats" in spy.stats


SHIPPED_ACL = Path(__file__).parent.parent / "deploy" / "secure" / "acl.json5"


async def test_with_the_shipped_acl_a_device_cannot_spend_another_devices_budget(pki):
    """cam-2 (authenticated by its certificate) tries to speak for cam-1 every way the keys allow:
    on cam-1's v2 key, on the v1 key, and on its own key with cam-1 in the body; cam-1's budget
    (burst 3) must be untouched, so its own Hello and Infers are answered."""
    endpoint = tls_endpoint()
    settings = ZenohSettings(
        listen=(endpoint,), tls=pki.tls(pki.server), access_control_file=SHIPPED_ACL
    )
    server = SegmentationServer(
        ServerConfig(server_id=SERVER, zenoh=settings, rate_limit_per_s=0.2, rate_limit_burst=3),
        CornerSquareSegmenter(),
    )
    await server.start()
    image = StillEncoder(codec="png").encode(np.zeros((24, 32, 3), np.uint8))
    as_cam_1 = encode_request(
        service=SERVICE_SEGMENTATION, method=METHOD_INFER, request_id=1, timeout_ms=1000,
        message=InferRequest(client_id="cam-1", frame_id=1, capture_time_s=0.0, image=image),
    )  # fmt: skip
    keys = {
        "cam-1's key": client_query_key(SERVER, "cam-1", SERVICE_SEGMENTATION, METHOD_INFER),
        "v1 key": server_query_key(SERVER, SERVICE_SEGMENTATION, METHOD_INFER),
        "own key": client_query_key(SERVER, "cam-2", SERVICE_SEGMENTATION, METHOD_INFER),
    }
    outcomes: dict[str, set[str]] = {}
    try:
        thief = device(endpoint, tls=pki.tls(pki.devices["cam-2"]))
        async with await AsyncZenoh.open(thief) as session:
            await asyncio.sleep(0.5)
            for name, key in keys.items():
                tries = await asyncio.gather(
                    *(session.request(key, as_cam_1, timeout_s=1.0) for _ in range(40)),
                    return_exceptions=True,
                )
                outcomes[name] = {
                    decode_reply(t).status.name if isinstance(t, bytes) else "no reply"
                    for t in tries
                }
        victim = await infer_once(device(endpoint, tls=pki.tls(pki.devices["cam-1"])))
    finally:
        await server.close()
    assert outcomes["cam-1's key"] == {"no reply"}  # the ACL drops them: not cam-2's keys
    assert outcomes["v1 key"] == {"no reply"}  # no v1 request key is allowed at all
    assert outcomes["own key"] <= {"INVALID_ARGUMENT", "RESOURCE_EXHAUSTED"}  # cam-2's budget
    assert "RESOURCE_EXHAUSTED" in outcomes["own key"]
    assert not isinstance(victim, Exception), victim  # Hello + Infer: 2 of cam-1's 3 tokens
    assert server.replies_by_status[StatusCode.OK] == 2
