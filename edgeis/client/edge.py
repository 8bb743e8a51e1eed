"""Typed calls to an edge server's Segmentation service over a transport (the client stub)."""

from __future__ import annotations

import itertools
from dataclasses import dataclass

from edgeis.protocol import (
    METHOD_HELLO,
    METHOD_INFER,
    SERVICE_SEGMENTATION,
    Hello,
    HelloReply,
    InferReply,
    InferRequest,
    ProtocolError,
    StatusCode,
    client_query_key,
    decode_reply,
    decode_reply_body,
    encode_request,
)
from edgeis.transport import Transport


class EdgeError(Exception):
    """The server answered with a non-OK status (or an unreadable reply)."""

    def __init__(self, status: StatusCode, detail: str) -> None:
        super().__init__(f"{status.name}: {detail}")
        self.status = status
        self.detail = detail


@dataclass(frozen=True)
class Exchange:
    """A reply and the bytes that crossed the network for it."""

    reply: InferReply
    bytes_up: int
    bytes_down: int


class EdgeStub:
    """Calls Hello and Infer on one server at a time, with per-call timeouts (seconds)."""

    def __init__(self, transport: Transport, *, timeout_s: float) -> None:
        self._transport = transport
        self._timeout_s = timeout_s
        self._ids = itertools.count(1)

    async def hello(self, server_id: str, hello: Hello) -> HelloReply:
        """Introduce this device to ``server_id``; its reply names the model and limits."""
        reply, _, _ = await self._call(server_id, METHOD_HELLO, hello, HelloReply, self._timeout_s)
        assert isinstance(reply, HelloReply)
        return reply

    async def infer(
        self, server_id: str, request: InferRequest, *, timeout_s: float | None = None
    ) -> Exchange:
        """Segment one frame on ``server_id`` (``timeout_s`` overrides the stub's timeout)."""
        reply, up, down = await self._call(
            server_id, METHOD_INFER, request, InferReply, timeout_s or self._timeout_s
        )
        assert isinstance(reply, InferReply)
        return Exchange(reply, up, down)

    async def _call(
        self,
        server_id: str,
        method: str,
        message: Hello | InferRequest,
        reply_type: type[HelloReply] | type[InferReply],
        timeout_s: float,
    ) -> tuple[HelloReply | InferReply, int, int]:
        request_id = next(self._ids)
        payload = encode_request(
            service=SERVICE_SEGMENTATION,
            method=method,
            request_id=request_id,
            timeout_ms=timeout_s * 1e3,
            message=message,
        )
        key = client_query_key(server_id, message.client_id, SERVICE_SEGMENTATION, method)
        raw = await self._transport.request(key, payload, timeout_s=timeout_s)
        try:
            envelope = decode_reply(raw)
            if envelope.request_id != request_id:
                raise EdgeError(
                    StatusCode.INTERNAL,
                    f"reply for request {envelope.request_id}, expected {request_id}",
                )
            if envelope.status != StatusCode.OK:
                raise EdgeError(envelope.status, envelope.detail)
            body = decode_reply_body(envelope, reply_type)
        except ProtocolError as error:
            raise EdgeError(StatusCode.INTERNAL, f"unreadable reply: {error}") from error
        return body, len(payload), len(raw)
