"""Identities on a live server: v2 keys bind the client id, v1 keys still served (deprecated),
Hello before Infer, fresh ids held to one shared Hello rate, request ids echoed, fixed details."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

from edgeis.client.edge import EdgeError, EdgeStub
from edgeis.encoding.still import StillEncoder
from edgeis.protocol import (
    METHOD_HELLO,
    METHOD_INFER,
    SERVICE_SEGMENTATION,
    Hello,
    ImagePayload,
    InferRequest,
    StatusCode,
    client_query_key,
    decode_reply,
    encode_request,
    server_query_key,
)
from edgeis.server.config import ServerConfig
from edgeis.server.service import SegmentationServer
from edgeis.transport import MemoryNetwork, Transport
from tests.helpers import CornerSquareSegmenter

SERVER = "edge-id"


def hello(client_id: str) -> Hello:
    return Hello(client_id=client_id, fx=1, fy=1, cx=0, cy=0, width=32, height=24, fps=30)


def infer(client_id: str, frame_id: int = 1) -> InferRequest:
    image = StillEncoder(codec="png").encode(np.zeros((24, 32, 3), np.uint8))
    return InferRequest(client_id=client_id, frame_id=frame_id, capture_time_s=0.0, image=image)


def payload(message: Hello | InferRequest, request_id: int = 7) -> bytes:
    method = METHOD_HELLO if isinstance(message, Hello) else METHOD_INFER
    return encode_request(
        service=SERVICE_SEGMENTATION, method=method, request_id=request_id, timeout_ms=3000,
        message=message,
    )  # fmt: skip


@pytest.fixture
async def served(request):
    network = MemoryNetwork()
    config = {"rate_limit_per_s": 1.0, "rate_limit_burst": 4.0, **getattr(request, "param", {})}
    server = SegmentationServer(
        ServerConfig(server_id=SERVER, **config), CornerSquareSegmenter(), connector=network.open
    )
    await server.start()
    client = await network.open()
    yield server, client
    await client.close()
    await server.close()


async def ask(client: Transport, key: str, data: bytes):
    return decode_reply(await client.request(key, data, timeout_s=3))


def v2(client_id: str, method: str = METHOD_INFER) -> str:
    return client_query_key(SERVER, client_id, SERVICE_SEGMENTATION, method)


async def test_infer_is_refused_before_hello_and_served_after(served):
    _, client = served
    stub = EdgeStub(client, timeout_s=3)
    with pytest.raises(EdgeError, match=r"^INVALID_ARGUMENT: client_id: has not said Hello"):
        await stub.infer(SERVER, infer("cam-1"))
    await stub.hello(SERVER, hello("cam-1"))
    assert (await stub.infer(SERVER, infer("cam-1"))).reply.instances


async def test_a_request_naming_another_client_is_refused_and_charged_to_its_key(served):
    server, client = served
    stub = EdgeStub(client, timeout_s=3)
    await stub.hello(SERVER, hello("victim"))
    await stub.hello(SERVER, hello("thief"))
    replies = [await ask(client, v2("thief"), payload(infer("victim"), i)) for i in range(6)]
    assert [r.status for r in replies[:3]] == [StatusCode.INVALID_ARGUMENT] * 3
    assert replies[0].detail == "client_id: differs from the client id of the request key"
    assert {r.status for r in replies[3:]} == {StatusCode.RESOURCE_EXHAUSTED}  # thief's budget
    assert [r.request_id for r in replies] == list(range(6))
    assert (await stub.infer(SERVER, infer("victim"))).reply.instances  # victim's is whole
    assert server.admission.rate is not None
    assert "thief" in server.admission.rate._buckets


async def test_v1_keys_are_served_with_a_deprecation_warning_once_per_client(served, caplog):
    _, client = served
    caplog.set_level(logging.WARNING, logger="edgeis.server.admission")
    old = server_query_key(SERVER, SERVICE_SEGMENTATION, METHOD_HELLO)
    for _ in range(2):
        assert (await ask(client, old, payload(hello("old-cam")))).status == StatusCode.OK
    old_infer = server_query_key(SERVER, SERVICE_SEGMENTATION, METHOD_INFER)
    assert (await ask(client, old_infer, payload(infer("old-cam")))).status == StatusCode.OK
    warnings = [r.getMessage() for r in caplog.records if "deprecated v1" in r.getMessage()]
    assert len(warnings) == 1 and "'old-cam'" in warnings[0]


@pytest.mark.parametrize(
    "served", [{"new_clients_per_s": 0.5, "new_clients_burst": 3.0}], indirect=True
)
async def test_fresh_ids_share_one_hello_bucket(served):
    _, client = served
    stub = EdgeStub(client, timeout_s=3)
    outcomes = []
    for n in range(6):
        try:
            await stub.hello(SERVER, hello(f"fresh-{n}"))
            outcomes.append("OK")
        except EdgeError as error:
            outcomes.append(error.status.name)
    assert outcomes == ["OK"] * 3 + ["RESOURCE_EXHAUSTED"] * 3
    await stub.hello(SERVER, hello("fresh-0"))  # a known identity says Hello again freely


async def test_request_ids_are_echoed_on_key_and_trailing_byte_errors(served):
    _, client = served
    data = payload(hello("cam-2"), request_id=4242)
    wrong_method = await ask(client, v2("cam-2", METHOD_INFER), data)  # key says Infer
    assert wrong_method.status == StatusCode.INVALID_ARGUMENT and wrong_method.request_id == 4242
    trailing = await ask(client, v2("cam-2", METHOD_HELLO), data + b"\x00\x01")
    assert trailing.status == StatusCode.INVALID_ARGUMENT and trailing.request_id == 4242
    assert trailing.detail == "request: 2 bytes after the message"
    duplicated = b"\x83\xa1v\x01\xa2id\x09\xa2id\x0a"  # a map whose "id" comes twice
    twice = await ask(client, v2("cam-2", METHOD_HELLO), duplicated)
    assert twice.status == StatusCode.INVALID_ARGUMENT and "the same key twice" in twice.detail


@pytest.mark.parametrize(
    "served",
    [{"allowed_source_refs": ("folder:/srv/clips/",), "rate_limit_per_s": None}],
    indirect=True,
)
async def test_no_detail_names_a_path_or_a_library(served, tmp_path):
    server, client = served
    server.segmenter.prepare = lambda ref: None  # a segmenter that opens sources
    stub = EdgeStub(client, timeout_s=3)
    await stub.hello(SERVER, hello("probe"))
    details = []
    refs = ["folder:~", "folder:/proc/self/cwd", f"folder:{tmp_path}", "folder:/srv/clips/../.."]
    for n, ref in enumerate(refs):
        request = InferRequest(
            client_id="probe", frame_id=n, capture_time_s=0.0, image=infer("probe").image,
            source_ref=ref,
        )  # fmt: skip
        details.append((await ask(client, v2("probe"), payload(request, n))).detail)
    bad_image = InferRequest(
        client_id="probe", frame_id=9, capture_time_s=0.0,
        image=ImagePayload(codec="webp", width=32, height=24, data=b"RIFF" * 9),
    )  # fmt: skip
    details.append((await ask(client, v2("probe"), payload(bad_image, 9))).detail)
    details.append((await ask(client, v2("probe"), b"\xc1\xc1")).detail)
    print("\n" + "\n".join(details))
    assert set(details[:4]) == {"source_ref: is not served here"}
    home, cwd = str(Path.home()), str(Path.cwd())
    for detail in details:
        assert home not in detail and cwd not in detail and str(tmp_path) not in detail
        assert "Error" not in detail and "errno" not in detail.lower() and "msgpack." not in detail
