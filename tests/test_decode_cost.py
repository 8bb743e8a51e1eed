"""Bounded decode cost: JPEG scans counted before decoding, decoding off the model thread in a
bounded pool with an abandonable deadline, and a real server that a hostile progressive JPEG
cannot hold up."""

from __future__ import annotations

import asyncio
import json
import statistics
import threading
import time

import cv2
import numpy as np
import pytest

from edgeis.bench.decode import many_scans, progressive_jpeg, scan_count, segments
from edgeis.client.edge import EdgeError, EdgeStub
from edgeis.datasets import open_source
from edgeis.encoding.still import StillEncoder
from edgeis.protocol import ImagePayload, InferRequest
from edgeis.server.config import ServerConfig
from edgeis.server.decodepool import DecodePool, DecodeRefused
from edgeis.server.imageguard import (
    MAX_JPEG_SCANS,
    ImageHeaderError,
    ImageTooCostly,
    check_image_header,
    jpeg_layout,
)
from edgeis.server.service import SegmentationServer
from edgeis.transport import AsyncZenoh, ZenohSettings
from tests.helpers import free_endpoint, greet

SERVER = "edge-dc"


def jpeg(data: bytes, width: int = 640, height: int = 480) -> ImagePayload:
    return ImagePayload(codec="jpeg", width=width, height=height, data=data)


def test_scans_are_counted_and_too_many_refused_before_any_decoder_runs() -> None:
    baseline = cv2.imencode(".jpg", np.zeros((48, 64, 3), np.uint8))[1].tobytes()
    assert jpeg_layout(baseline) == (64, 48, 1)
    assert jpeg_layout(progressive_jpeg()) == (640, 480, scan_count(progressive_jpeg()))
    assert scan_count(progressive_jpeg()) == 10  # libjpeg's progressive script
    within = many_scans(MAX_JPEG_SCANS - 10)
    assert jpeg_layout(within)[2] == MAX_JPEG_SCANS
    assert check_image_header(jpeg(within)) == 640 * 480 * MAX_JPEG_SCANS  # pixel-scans
    with pytest.raises(ImageTooCostly, match=f"more than {MAX_JPEG_SCANS} scans"):
        check_image_header(jpeg(many_scans(MAX_JPEG_SCANS - 9)))
    hostile = many_scans(600_000)  # ~7 MB of 12-byte scans: minutes of decoding
    started = time.perf_counter()
    with pytest.raises(ImageTooCostly):
        check_image_header(jpeg(hostile))
    assert time.perf_counter() - started < 0.5  # it stops at scan 65, it does not walk 7 MB


def test_a_jpeg_of_tiny_segments_is_refused_by_its_segment_count() -> None:
    data = progressive_jpeg()
    sof_end = next(end for marker, _, end in segments(data) if marker == 0xC2)
    comments = b"\xff\xfe\x00\x02" * 600  # 600 empty COM segments
    with pytest.raises(ImageTooCostly, match="more than 512 segments"):
        jpeg_layout(data[:sof_end] + comments + data[sof_end:])
    # before the frame header, MAX_JPEG_SEGMENTS bounds what is read
    with pytest.raises(ImageHeaderError, match="no frame header in its first 64 segments"):
        jpeg_layout(data[:2] + comments + data[2:])


def slow_decoder(release: threading.Event, started: threading.Event):
    def decode(payload: ImagePayload) -> np.ndarray:
        started.set()
        release.wait(10.0)
        return np.zeros((payload.height, payload.width, 3), np.uint8)

    return decode


async def test_a_decode_past_its_deadline_is_abandoned_and_keeps_its_slot() -> None:
    release, started = threading.Event(), threading.Event()
    pool = DecodePool(
        workers=1, max_waiting=0, deadline_ms=100, decoder=slow_decoder(release, started)
    )
    payload = jpeg(b"x", 8, 8)
    began = time.monotonic()
    with pytest.raises(DecodeRefused) as caught:
        await pool.decode(payload, deadline=time.monotonic() + 10)
    assert caught.value.reason == "deadline" and time.monotonic() - began < 1.0
    assert pool.held == 1 and pool.abandoned == 1  # still running: its slot stays taken
    with pytest.raises(DecodeRefused) as busy:
        await pool.decode(payload, deadline=time.monotonic() + 10)
    assert busy.value.reason == "busy"
    release.set()
    for _ in range(100):
        if pool.held == 0:
            break
        await asyncio.sleep(0.01)
    assert pool.held == 0
    decoded = await pool.decode(payload, deadline=time.monotonic() + 10)
    assert decoded.image.shape == (8, 8, 3)
    pool.close()


async def test_the_request_deadline_bounds_a_decode_too() -> None:
    release, started = threading.Event(), threading.Event()
    pool = DecodePool(
        workers=2, max_waiting=2, deadline_ms=5000, decoder=slow_decoder(release, started)
    )
    began = time.monotonic()
    with pytest.raises(DecodeRefused, match="longer than"):
        await pool.decode(jpeg(b"x", 8, 8), deadline=time.monotonic() + 0.05)
    assert time.monotonic() - began < 1.0
    release.set()
    pool.close()


class TimedSegmenter:
    """Finds nothing; records the thread it ran on."""

    name = "timed"
    class_names = ("background", "box")
    input_sides = (0, 0)

    def __init__(self) -> None:
        self.threads: set[str] = set()

    def segment(self, tasks):
        self.threads.add(threading.current_thread().name)
        return [[] for _ in tasks]


def normal_frame() -> ImagePayload:
    image = open_source("synthetic:medium:frames=2").frame(1).image
    return StillEncoder(codec="jpeg", quality=90).encode(image)


async def test_no_hostile_jpeg_holds_the_model_thread_longer_than_twice_a_normal_decode():
    endpoint = free_endpoint()
    segmenter = TimedSegmenter()
    server = SegmentationServer(
        ServerConfig(
            server_id=SERVER, zenoh=ZenohSettings.for_server(endpoint), max_batch=1,
            rate_limit_per_s=None, decode_pixels_per_s=None,
        ),
        segmenter,
    )  # fmt: skip
    await server.start()
    normal = normal_frame()
    cases = {
        "normal": normal,
        "progressive, 64 scans": jpeg(many_scans(MAX_JPEG_SCANS - 10)),
        "progressive 1080p, 64 scans": jpeg(
            many_scans(MAX_JPEG_SCANS - 10, 1920, 1080), 1920, 1080
        ),
        "progressive, 600000 scans": jpeg(many_scans(600_000)),
    }
    held_ms: dict[str, list[float]] = {name: [] for name in cases}
    statuses: dict[str, set[str]] = {name: set() for name in cases}
    decode_ms: list[float] = []
    try:
        async with await AsyncZenoh.open(ZenohSettings.for_client(endpoint)) as client:
            await asyncio.sleep(0.3)
            await greet(client, SERVER, "cam")
            stub = EdgeStub(client, timeout_s=10.0)
            for round_ in range(5):  # interleaved, medians compared
                started = time.perf_counter()
                cv2.imdecode(np.frombuffer(normal.data, np.uint8), cv2.IMREAD_COLOR)
                decode_ms.append((time.perf_counter() - started) * 1e3)
                for name, image in cases.items():
                    before = server.metrics.model.total()
                    request = InferRequest(
                        client_id="cam", frame_id=round_, capture_time_s=0.0, image=image
                    )
                    try:
                        await stub.infer(SERVER, request)
                        statuses[name].add("OK")
                    except EdgeError as error:
                        statuses[name].add(f"{error.status.name}: {error.detail}")
                    held_ms[name].append((server.metrics.model.total() - before) * 1e3)
    finally:
        await server.close()
    normal_decode = statistics.median(decode_ms)
    worst = {name: max(times) for name, times in held_ms.items()}
    print(f"\nnormal frame decode {normal_decode:.2f} ms; model thread held (max of 5): "
          + ", ".join(f"{name} {ms:.2f} ms" for name, ms in worst.items()))  # fmt: skip
    assert all(ms <= 2 * normal_decode for ms in worst.values()), worst
    assert statuses["normal"] == {"OK"} and statuses["progressive, 64 scans"] == {"OK"}
    assert statuses["progressive, 600000 scans"] == {
        "INVALID_ARGUMENT: image: would cost too much to decode"
    }
    assert server.metrics.decode_refused.value(reason="too_costly") == 5
    assert segmenter.threads == {"segmenter_0"}  # the model ran in its worker only


def test_the_decode_benchmark_writes_its_measurements(tmp_path, capsys):
    from edgeis.bench.decode import main

    assert main(["--rounds", "1", "--json", str(tmp_path / "decode.json")]) == 0
    result = json.loads((tmp_path / "decode.json").read_text())
    assert [row["scans"] for row in result["decodes"]] == [1, 10, MAX_JPEG_SCANS, 3010, 30010]
    assert result["guard"]["scans"] == 600_010 and result["guard"]["ms"] > 0
    assert "x normal" in capsys.readouterr().out
