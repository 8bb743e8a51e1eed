"""The device: capture pacing, offload policy, reply handling, against a real server (in-memory
transport sessions; one device run over real zenoh on loopback as well)."""

from __future__ import annotations

import asyncio
import json
import math
import time

import numpy as np
import pytest

from edgeis.camera import CameraIntrinsics
from edgeis.client.config import ClientConfig
from edgeis.client.device import DeviceClient
from edgeis.client.interfaces import TrackedMask
from edgeis.client.keyframes import BestEffortPolicy
from edgeis.client.trackers.hold import HoldLastMask
from edgeis.datasets import Frame, GroundTruth
from edgeis.masks import resized_mask
from edgeis.server.config import SegmenterConfig, ServerConfig
from edgeis.server.segmenters import Detection
from edgeis.server.service import SegmentationServer
from edgeis.transport import AsyncZenoh, MemoryNetwork, ZenohSettings
from tests.helpers import free_endpoint

H, W = 96, 128


class SquareScene:
    """A frame source: a grey frame with one 'box' square that moves 1 px right per frame."""

    ref = "test:square"
    fps = 30.0
    class_names = ("background", "box")
    intrinsics = CameraIntrinsics(fx=100, fy=100, cx=64, cy=48, width=W, height=H)

    def __len__(self) -> int:
        return 600

    def frame(self, index: int) -> Frame:
        image = np.full((H, W, 3), 90, np.uint8)
        imap = np.zeros((H, W), np.int32)
        x = 20 + index % 60
        imap[30:60, x : x + 30] = 1
        image[imap == 1] = 200
        return Frame(
            index=index,
            time_s=index / self.fps,
            image=image,
            truth=GroundTruth(instance_map=imap, classes={1: 1}),
        )


class SceneTruthSegmenter:
    """Answers with SquareScene's ground truth after a fixed delay; records concurrency."""

    name = "scene-truth"
    class_names = SquareScene.class_names
    input_sides = (0, 0)

    def __init__(self, delay_s: float, input_sides: tuple[int, int] = (0, 0)) -> None:
        self.delay_s = delay_s
        self.input_sides = input_sides
        self.frames: list[int] = []
        self.sizes: set[tuple[int, int]] = set()  # (width, height) of the images it was given

    def segment(self, tasks):
        time.sleep(self.delay_s)
        self.frames += [t.frame_id for t in tasks]
        scene = SquareScene()
        found = []
        for t in tasks:
            self.sizes.add((t.image.shape[1], t.image.shape[0]))
            h, w = t.mask_shape  # the captured size, for a frame sent smaller
            truth = resized_mask(scene.frame(t.frame_id).truth.mask(1), w, h)
            found.append([Detection(class_id=1, score=1.0, mask=truth)])
        return found


def test_best_effort_policy_allows_only_max_in_flight():
    policy = BestEffortPolicy(max_in_flight=1)
    assert policy.should_send(0)
    policy.sent()
    assert not policy.should_send(1)
    policy.finished()
    assert policy.should_send(2)
    with pytest.raises(RuntimeError):
        policy.finished()
        policy.finished()


def test_hold_last_mask_keeps_the_newest_update():
    tracker = HoldLastMask()
    assert tracker.predict(0, np.zeros((H, W, 3), np.uint8)) == []
    mask = np.zeros((H, W), bool)
    newer = TrackedMask(
        instance_id=1, class_id=1, score=1, mask=mask, source_frame=5, method="edge"
    )
    older = TrackedMask(
        instance_id=1, class_id=1, score=1, mask=mask, source_frame=3, method="edge"
    )
    tracker.update(5, None, [newer])
    tracker.update(3, None, [older])
    (shown,) = tracker.predict(9, None)
    assert shown.source_frame == 5 and shown.method == "hold"


async def test_capture_is_paced_at_source_rate_without_a_server():
    config = ClientConfig(client_id="dev-alone", server_wait_s=0.0)
    started = time.monotonic()
    device = DeviceClient(config, source=SquareScene(), connector=MemoryNetwork().open)
    report = await device.run(1.0)
    elapsed = time.monotonic() - started
    assert report.frames + report.dropped == 30
    assert report.frames >= 25
    assert 0.95 <= elapsed < 3.0
    assert report.offloads_sent == 0 and report.errors == {}
    assert report.no_server == report.frames  # it would have sent every frame
    assert report.mean_iou == 0.0  # nothing to show, every object missed


async def run_against(segmenter, connector, seconds: float, **client):
    """A SquareScene device's report after ``seconds`` against a server of ``segmenter``."""
    endpoint = free_endpoint()
    server = SegmentationServer(
        ServerConfig(server_id="edge-t", zenoh=ZenohSettings.for_server(endpoint)), segmenter,
        connector=connector,
    )  # fmt: skip
    await server.start()
    try:
        config = ClientConfig(client_id="dev-1", zenoh=ZenohSettings.for_client(endpoint), **client)
        return await DeviceClient(config, source=SquareScene(), connector=connector).run(seconds)
    finally:
        await server.close()


@pytest.mark.parametrize("transport", ["memory", "zenoh"])
async def test_offloads_one_at_a_time_and_shows_the_replies(transport: str):
    segmenter = SceneTruthSegmenter(delay_s=0.1)
    connector = AsyncZenoh.open if transport == "zenoh" else MemoryNetwork().open
    report = await run_against(segmenter, connector, 1.5)
    assert report.server_id == "edge-t"
    # one request at a time, each >= 100 ms of model time: at most 15 in 1.5 s
    assert 5 <= report.offloads_answered <= 15
    assert report.offloads_sent - report.offloads_answered <= 1  # the last one may be abandoned
    assert max(np.diff(sorted(segmenter.frames))) >= 3  # frames in between were not sent
    assert report.rtt_ms_p50 >= 100
    # the square moves 1 px/frame, so holding a mask a few frames old keeps most of the overlap
    assert 0.5 < report.mean_iou < 1.0
    assert report.mask_age_ms_p50 >= 100
    assert report.bytes_up > 0 and report.bytes_down > 0


@pytest.mark.parametrize(
    ("send_size", "sent"), [("model", (64, 48)), ("captured", (W, H))]
)  # fmt: skip
async def test_frames_go_at_the_size_the_servers_model_takes(send_size, sent):
    segmenter = SceneTruthSegmenter(delay_s=0.05, input_sides=(48, 64))
    report = await run_against(segmenter, MemoryNetwork().open, 1.0, send_size=send_size)
    assert segmenter.sizes == {sent} and report.offloads_answered >= 3
    assert report.mean_iou > 0.7  # the replies' contours, drawn back at the camera's size


async def test_mobile_only_runs_the_model_on_the_device_and_sends_nothing():
    on_device = SegmenterConfig(name="oracle", oracle_per_image_ms=100.0)
    config = ClientConfig(
        client_id="dev-mobile", source="synthetic:easy:seed=1", on_device=on_device
    )
    report = await DeviceClient(config).run(1.5)
    assert report.server_id == "on-device" and report.errors == {}
    assert 2 <= report.offloads_answered <= 15  # one model run at a time, >= 100 ms each
    assert report.rtt_ms_p50 >= 100 and report.bytes_up == report.bytes_down == 0
    assert report.frames > report.offloads_answered  # tracking went on during model runs
    assert report.mean_iou > 0.3  # the oracle's masks, held while the camera moves


class SlowCamera(SquareScene):
    """SquareScene whose frames take 45 ms each to produce (longer than a frame period)."""

    def frame(self, index: int) -> Frame:
        time.sleep(0.045)
        return super().frame(index)


@pytest.mark.parametrize("preload", [False, True])
async def test_preloaded_frames_cost_the_device_loop_nothing(preload: bool):
    config = ClientConfig(client_id="dev-pre", server_wait_s=0.0, preload=preload)
    device = DeviceClient(config, source=SlowCamera(), connector=MemoryNetwork().open)
    report = await device.run(1.0)
    assert report.frames + report.dropped == 30
    if preload:  # every camera frame is processed, from memory
        assert report.frames >= 25 and len(device.source) == 30
    else:  # the 45 ms frame source makes the device drop frames
        assert report.frames <= 24


async def test_overlay_video_and_pngs_are_written(tmp_path):
    config = ClientConfig(
        client_id="dev-2",
        server_wait_s=0.0,
        video_out=tmp_path / "o.mp4",
        png_dir=tmp_path / "png",
    )
    device = DeviceClient(config, source=SquareScene(), connector=MemoryNetwork().open)
    report = await device.run(0.3)
    assert (tmp_path / "o.mp4").stat().st_size > 0
    # the overlay writer may drop frames when it falls behind; it never holds the device up
    assert 0 < len(list((tmp_path / "png").glob("*.png"))) <= report.frames
    await asyncio.sleep(0)


def test_samples_keep_percentiles_in_bounded_memory():
    from edgeis.client.report import Samples

    samples = Samples(capacity=1000, seed=1)
    for value in range(100_000):
        samples.append(float(value))
    assert len(samples) == 100_000
    assert len(samples._values) == 1000
    assert abs(samples.percentile(50) - 50_000) < 5_000  # a uniform sample of 0..99,999
    samples.append(-1.0)
    samples.replace_last(7.0)
    assert -1.0 not in samples._values
    small = Samples(capacity=10)
    for value in (3.0, 1.0, 2.0):
        small.append(value)
    assert small.percentile(50) == 2.0


async def test_trace_has_a_line_per_frame_and_per_result(tmp_path):
    path = tmp_path / "trace.jsonl"
    on_device = SegmenterConfig(name="oracle", oracle_per_image_ms=100.0)
    config = ClientConfig(
        client_id="dev-trace", source="synthetic:easy:seed=1", on_device=on_device, trace=path
    )
    report = await DeviceClient(config).run(1.5)
    lines = [json.loads(line) for line in path.read_text().splitlines()]
    frames = [r for r in lines if r["event"] == "frame"]
    results = [r for r in lines if r["event"] == "result"]
    assert len(frames) == report.frames and report.offloads_answered >= 2
    # The run's end can cancel the last request between its result reaching the tracker and
    # its being counted as answered.
    assert len(results) in (report.offloads_answered, report.offloads_answered + 1)
    indices = [r["index"] for r in frames]
    assert indices == sorted(indices) and frames[0]["mask_age_ms"] is None
    first = results[0]["after_frame"]
    assert first >= results[0]["frame"]  # a result reaches the tracker after its own frame
    before = [o for r in frames if r["index"] <= first for o in r["objects"]]
    after = [o for r in frames if r["index"] > first for o in r["objects"]]
    assert before and all(o["iou"] == 0.0 and o["instance"] is None for o in before)
    assert after and any(o["iou"] > 0.5 and o["method"] for o in after)
    scored = sum(len(r["objects"]) for r in frames)
    assert scored == report.objects_scored
    assert report.first_mask_s == pytest.approx(
        min(r["capture_s"] for r in frames if r["index"] > first), abs=1e-3
    )  # the trace rounds times to 0.1 ms


def test_trace_summary_splits_before_and_after_the_first_result(tmp_path):
    from edgeis.client.trace import MISSED, main, summarise

    def frame(index, *objects):
        return {"event": "frame", "index": index, "capture_s": index / 30, "device_ms": 5.0,
                "mask_age_ms": None, "false_positives": 0,
                "objects": [{"truth": t, "iou": i, "instance": None if m is None else t,
                             "method": m} for t, i, m in objects]}  # fmt: skip

    lines = [
        frame(0, (1, 0.0, None), (2, 0.0, None)),
        {"event": "result", "frame": 0, "after_frame": 1, "instances": 2},
        frame(1, (1, 0.0, None)),  # processed before the result reached the tracker
        frame(2, (1, 0.9, "vo"), (2, 0.7, "flow"), (3, 0.0, None)),
        frame(3, (1, 0.8, "vo")),
    ]
    path = tmp_path / "t.jsonl"
    path.write_text("".join(json.dumps(line) + "\n" for line in lines))
    summary = summarise(path)
    assert (summary.frames, summary.results, summary.first_result_after) == (4, 1, 1)
    assert summary.missed_before == 3
    assert summary.by_method == {
        "flow": (1, pytest.approx(0.7)), "vo": (2, pytest.approx(0.85)), MISSED: (1, 0.0)
    }  # fmt: skip
    assert main([str(path)]) == 0
    path.write_text(json.dumps(lines[0]) + "\n{not json\n")
    with pytest.raises(ValueError, match=r"t\.jsonl:2"):
        summarise(path)
    assert main([str(path)]) == 2


async def test_an_unwritable_trace_fails_before_the_run_starts(tmp_path):
    config = ClientConfig(
        client_id="dev-bad-trace", server_wait_s=5.0, trace=tmp_path / "missing" / "t.jsonl"
    )
    started = time.monotonic()
    device = DeviceClient(config, source=SquareScene(), connector=MemoryNetwork().open)
    with pytest.raises(FileNotFoundError):
        await device.run(1.0)
    assert time.monotonic() - started < 2.0  # not after waiting for a server


@pytest.mark.parametrize(("frames", "fps"), [(57, 25.0), (61, 29.97), (600, 30.0)])
def test_a_whole_source_is_every_one_of_its_frames(frames: int, fps: float):
    """len / fps seconds of a source hold all its frames (int(57 / 25 * 25) is 56)."""

    class Clip(SquareScene):
        def __len__(self) -> int:
            return frames

    clip = Clip()
    clip.fps = fps
    device = DeviceClient(ClientConfig(client_id="dev-count"), source=clip)
    assert device.frame_count(frames / fps) == frames
    assert device.frame_count(1.0) == min(frames, math.ceil(fps))
    assert device.frame_count(100.0) == frames and device.frame_count(1e-9) == 1
