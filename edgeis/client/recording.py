"""Recorded request streams: what a device sent and when, for replaying against real servers.

A ``RequestRecorder`` is a ``DevicePipeline`` observer: every request the device core builds is
written with the time it left the device (s from the run's start), whether the device was live
(``edgeis-client --record``) or simulated (``edgeis field --record``). ``read_stream`` reads a
stream back for ``edgeis loadtest --replay``.

The file is a sequence of msgpack objects: a header ``{"format": "edgeis-requests", "version":
1, "client_id", "fps", "hello": <Hello wire map>}``, then one ``{"t": send_s, "request": <the
InferRequest message bytes, as edgeis.protocol.encode_message writes them>}`` per request. The
request bytes are the protocol's own, so a stream holds each request's frame, priors,
new-content boxes and region layout exactly as sent.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import msgpack

from edgeis.client.pipeline import PipelineObserver, RequestBuilt
from edgeis.protocol import Hello, InferRequest, ProtocolError, decode_message, encode_message

STREAM_FORMAT = "edgeis-requests"
STREAM_VERSION = 1
STREAM_SUFFIX = ".edgeis-requests"
MAX_RECORD_BYTES = 16 * 1024 * 1024


class StreamError(ValueError):
    """A file that is not a readable request stream."""


@dataclass(frozen=True)
class RecordedRequest:
    """One request of a stream: when it left the device (s from the run's start) and what it
    was."""

    send_s: float
    request: InferRequest


@dataclass(frozen=True)
class RequestStream:
    """A device's recorded requests, in the order sent."""

    path: Path
    client_id: str
    fps: float
    hello: Hello
    requests: tuple[RecordedRequest, ...]

    @property
    def duration_s(self) -> float:
        """Send time of the last request, s (0 for none)."""
        return self.requests[-1].send_s if self.requests else 0.0


class RequestRecorder(PipelineObserver):
    """Writes every request the pipeline builds to ``path`` (see the module docstring); the
    file is complete after ``close``."""

    def __init__(self, path: Path, *, hello: Hello) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._file: BinaryIO = path.open("wb")
        self._packer = msgpack.Packer(use_bin_type=True)
        self.count = 0
        self._write({
            "format": STREAM_FORMAT, "version": STREAM_VERSION, "client_id": hello.client_id,
            "fps": hello.fps, "hello": hello.to_wire(),
        })  # fmt: skip

    def request_built(self, event: RequestBuilt) -> None:
        send_s = event.now_s + event.prepare_ms / 1e3  # it leaves once encoded
        self._write({"t": round(send_s, 6), "request": encode_message(event.request)})
        self.count += 1

    def close(self) -> None:
        self._file.close()

    def _write(self, record: dict[str, object]) -> None:
        self._file.write(self._packer.pack(record))


def _records(path: Path) -> Iterator[object]:
    try:
        with path.open("rb") as file:
            unpacker = msgpack.Unpacker(file, raw=False, max_buffer_size=MAX_RECORD_BYTES)
            yield from unpacker
    except (msgpack.UnpackException, ValueError) as error:
        raise StreamError(f"{path}: not a request stream (unreadable msgpack)") from error


def read_stream(path: Path) -> RequestStream:
    """The stream in ``path`` (StreamError naming the file and what is wrong)."""
    records = _records(path)
    header = next(records, None)
    if not isinstance(header, dict) or header.get("format") != STREAM_FORMAT:
        raise StreamError(f"{path}: not a request stream (no {STREAM_FORMAT!r} header)")
    if header.get("version") != STREAM_VERSION:
        raise StreamError(
            f"{path}: stream version {header.get('version')!r}, this build reads {STREAM_VERSION}"
        )
    try:
        hello = Hello.from_wire(header["hello"])
        requests = []
        for number, record in enumerate(records, start=1):
            if not isinstance(record, dict) or set(record) != {"t", "request"}:
                raise StreamError(f"{path}: record {number} is not {{t, request}}")
            request = decode_message(record["request"], InferRequest)
            requests.append(RecordedRequest(send_s=float(record["t"]), request=request))
    except (KeyError, TypeError, ProtocolError) as error:
        raise StreamError(f"{path}: a record does not hold a valid request ({error})") from error
    if any(b.send_s < a.send_s for a, b in itertools.pairwise(requests)):
        raise StreamError(f"{path}: send times go backwards")
    return RequestStream(
        path=path, client_id=hello.client_id, fps=hello.fps, hello=hello,
        requests=tuple(requests),
    )  # fmt: skip
