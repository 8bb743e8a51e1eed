"""Recorded request streams, and their replay against a real server over real zenoh."""

from __future__ import annotations

from pathlib import Path

import msgpack
import numpy as np
import pytest

from edgeis.camera import CameraIntrinsics
from edgeis.client.config import ClientConfig
from edgeis.client.pipeline import DevicePipeline, FixedCost, device_hello
from edgeis.client.recording import RequestRecorder, StreamError, read_stream
from edgeis.datasets import Frame, GroundTruth
from edgeis.loadtest.replay import ReplayStage, replay_knee, run_replay_stage
from edgeis.server.config import ServerConfig
from edgeis.server.service import SegmentationServer
from edgeis.transport import ZenohSettings
from tests.helpers import CornerSquareSegmenter, free_endpoint

H, W = 96, 128
K = CameraIntrinsics(fx=100, fy=100, cx=64, cy=48, width=W, height=H)


def _frame(index: int) -> Frame:
    image = np.full((H, W, 3), 90, np.uint8)
    imap = np.zeros((H, W), np.int32)
    imap[30:60, 20:50] = 1
    image[imap == 1] = 200
    return Frame(index=index, time_s=index / 30, image=image,
                 truth=GroundTruth(instance_map=imap, classes={1: 1}))  # fmt: skip


def _record(path: Path, frames: int = 12) -> int:
    """A pipeline that sends every third frame, recorded to ``path``; requests written."""
    client = ClientConfig(client_id="rec-dev", tracker="hold", codec="jpeg")
    pipeline = DevicePipeline.from_config(
        client, fps=30.0, source_ref="test:square", intrinsics=K, cost=FixedCost(),
    )  # fmt: skip
    recorder = RequestRecorder(path, hello=device_hello("rec-dev", K, fps=30.0, tracker="hold"))
    pipeline.observers.append(recorder)
    for index in range(frames):
        step = pipeline.process(_frame(index))
        if index % 3 == 0:
            pipeline.begin_offload()
            pipeline.encode(step, capture_time_s=1.0, now_s=index / 30)
            pipeline.end_offload()
    recorder.close()
    return recorder.count


def test_a_recorded_stream_reads_back_request_for_request(tmp_path):
    path = tmp_path / "dev.edgeis-requests"
    assert _record(path) == 4
    stream = read_stream(path)
    assert stream.client_id == "rec-dev" and stream.fps == 30.0 and stream.hello.width == W
    assert [r.request.frame_id for r in stream.requests] == [0, 3, 6, 9]
    sends = [r.send_s for r in stream.requests]
    assert sends == pytest.approx([i / 30 + 0.005 for i in (0, 3, 6, 9)])  # + prepare 5 ms
    assert stream.requests[0].request.image.width == W


def test_a_file_that_is_not_a_stream_is_refused_by_name(tmp_path):
    junk = tmp_path / "junk.edgeis-requests"
    junk.write_bytes(msgpack.packb({"format": "something-else"}))
    with pytest.raises(StreamError, match=r"junk\.edgeis-requests: not a request stream"):
        read_stream(junk)
    newer = tmp_path / "newer.edgeis-requests"
    newer.write_bytes(msgpack.packb({"format": "edgeis-requests", "version": 99}))
    with pytest.raises(StreamError, match="stream version 99"):
        read_stream(newer)


def test_the_knee_is_where_p95_latency_doubles():
    stages = [{"clients": c, "offered_per_s": 5.0 * c, "latency_ms_p95": p}
              for c, p in ((1, 40.0), (2, 50.0), (4, 85.0), (8, 300.0))]  # fmt: skip
    assert replay_knee(stages) == {"clients": 4, "offered_per_s": 20.0}
    assert replay_knee(stages[:2]) is None


async def test_replaying_devices_load_a_real_server_and_every_reply_is_counted(tmp_path):
    path = tmp_path / "dev.edgeis-requests"
    _record(path, frames=30)
    stream = read_stream(path)
    endpoint = free_endpoint()
    config = ServerConfig(server_id="edge-r", zenoh=ZenohSettings.for_server(endpoint),
                          allowed_source_refs=("test:",))  # fmt: skip
    async with SegmentationServer(config, CornerSquareSegmenter()):
        outcomes = await run_replay_stage(
            streams=[stream], clients=3, networks=["none", "none", "wifi-5ghz"],
            router=endpoint, rate_scale=2.0, seconds=10.0, request_timeout_s=5.0,
        )  # fmt: skip
    row = ReplayStage(clients=3, seconds=0.5, outcomes=outcomes).to_dict()
    assert row["requests"] == 3 * len(stream.requests) == row["status_counts"]["OK"]
    assert [d["client_id"] for d in row["devices"]] == ["replay-0", "replay-1", "replay-2"]
    assert 0 < row["latency_ms_p50"] <= row["latency_ms_p99"]
    assert row["fairness_answered"] == pytest.approx(1.0)
