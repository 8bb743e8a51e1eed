"""The device core without I/O: frames and replies in, shown masks and requests out."""

from __future__ import annotations

import ast
import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

from edgeis.camera import CameraIntrinsics
from edgeis.client.config import ClientConfig
from edgeis.client.observers import Scoring
from edgeis.client.pipeline import (
    MAX_PACE_S,
    DevicePipeline,
    FixedCost,
    FrameShown,
    MeasuredCost,
    PipelineObserver,
    RequestBuilt,
    ResultApplied,
)
from edgeis.datasets import Frame, GroundTruth
from edgeis.masks import mask_to_rings, resized_mask
from edgeis.protocol import InferReply, InferRequest, Instance, ServerTimings, full_frame_box

H, W = 96, 128
K = CameraIntrinsics(fx=100, fy=100, cx=64, cy=48, width=W, height=H)


def _frame(index: int) -> Frame:
    image = np.full((H, W, 3), 90, np.uint8)
    imap = np.zeros((H, W), np.int32)
    imap[30:60, 20 + index : 50 + index] = 1
    image[imap == 1] = 200
    return Frame(index=index, time_s=index / 30, image=image,
                 truth=GroundTruth(instance_map=imap, classes={1: 1}))  # fmt: skip


class Log(PipelineObserver):
    def __init__(self) -> None:
        self.events: list[object] = []

    def frame_shown(self, event: FrameShown) -> None:
        self.events.append(event)

    def request_built(self, event: RequestBuilt) -> None:
        self.events.append(event)

    def result_applied(self, event: ResultApplied) -> None:
        self.events.append(event)


def _pipeline(**config) -> tuple[DevicePipeline, Log]:
    log = Log()
    client = ClientConfig(client_id="dev-t", **({"tracker": "hold", "codec": "jpeg"} | config))
    pipeline = DevicePipeline.from_config(
        client, fps=30.0, source_ref="test:square", intrinsics=K,
        cost=FixedCost(process_ms=7.0, prepare_ms=4.0, accept_ms=2.0),
    )  # fmt: skip
    pipeline.observers += [Scoring(pipeline.recorder), log]
    return pipeline, log


def _reply_for(frame: Frame) -> InferReply:
    rings = mask_to_rings(frame.truth.mask(1))
    instance = Instance(class_id=1, score=0.9, box=(20.0, 30.0, 50.0, 60.0), rings=rings)
    timings = ServerTimings(queued_ms=0.0, decode_ms=1.0, model_ms=5.0, encode_ms=1.0,
                            batch_size=1)  # fmt: skip
    return InferReply(frame_id=frame.index, server_id="edge-t", instances=(instance,),
                      timings=timings)  # fmt: skip


def test_a_frame_a_request_and_a_reply_drive_the_tracker_with_stated_costs():
    pipeline, log = _pipeline()
    first = pipeline.process(_frame(0))
    assert first.send and first.shown == [] and first.device_ms == 7.0
    pipeline.begin_offload()
    assert not pipeline.process(_frame(1)).send  # the one slot is taken
    built = pipeline.encode(first, capture_time_s=100.0, now_s=0.04)
    assert built.prepare_ms == 4.0 and built.request.frame_id == 0
    assert built.request.client_id == "dev-t" and built.request.source_ref == "test:square"
    assert pipeline.accept_reply(first, _reply_for(_frame(0)), built.request) == 2.0
    pipeline.answered(rtt_ms=50.0, bytes_up=built.request.image.data.__len__(), bytes_down=99)
    pipeline.end_offload()
    later = pipeline.process(_frame(3))
    assert later.send and [m.source_frame for m in later.shown] == [0]  # held from frame 0
    report = pipeline.recorder.report(0.2)
    assert report.frames == 3 and report.offloads_sent == 1 and report.offloads_answered == 1
    assert report.mask_age_ms_p50 == pytest.approx(100.0)  # 3 frames at 30 fps
    assert report.server_model_ms_p50 == 5.0  # what the reply says its model took
    assert 0.0 < report.mean_iou < 1.0  # unscored before the result, scored after
    kinds = [type(e).__name__ for e in log.events]
    assert kinds == ["FrameShown", "FrameShown", "RequestBuilt", "ResultApplied", "FrameShown"]
    applied = log.events[3]
    assert applied.frame_index == 0 and applied.after_frame == 1 and applied.instances == 1


def test_a_failed_offload_frees_the_slot_and_counts_its_reason():
    pipeline, _ = _pipeline()
    step = pipeline.process(_frame(0))
    pipeline.begin_offload()
    pipeline.failed("RequestTimeout")
    pipeline.end_offload()
    assert pipeline.process(_frame(1)).send
    assert pipeline.recorder.report(0.1).errors == {"RequestTimeout": 1}
    assert not step.shown


def test_measured_cost_reads_the_injected_clock_only():
    ticks = iter([1.0, 1.25])
    meter = MeasuredCost(lambda: next(ticks))
    assert meter.run("process", lambda: "done") == ("done", 250.0)


def test_the_core_imports_no_event_loop_network_or_threads():
    tree = ast.parse(Path(sys.modules[DevicePipeline.__module__].__file__).read_text())
    imported = {alias.name.split(".")[0] for node in ast.walk(tree)
                if isinstance(node, ast.Import) for alias in node.names}  # fmt: skip
    imported |= {node.module.split(".")[0] for node in ast.walk(tree)
                 if isinstance(node, ast.ImportFrom) and node.module}  # fmt: skip
    assert not imported & {"asyncio", "zenoh", "threading", "concurrent", "socket"}
    clock_reads = [node for node in ast.walk(tree) if isinstance(node, ast.Call)
                   and isinstance(node.func, ast.Attribute) and node.func.attr in
                   {"perf_counter", "time", "monotonic", "thread_time"}]  # fmt: skip
    assert not clock_reads  # the time module is only passed in as a default clock


def _paced_reply(pipeline: DevicePipeline, index: int, queued_ms: float) -> None:
    """Send frame ``index`` and answer it after ``queued_ms`` in the queue (model: 100 ms)."""
    step = pipeline.process(_frame(index))
    pipeline.begin_offload()
    sent = pipeline.encode(step, capture_time_s=index / 30, now_s=index / 30).request
    reply = _reply_for(_frame(index))
    timings = dataclasses.replace(reply.timings, queued_ms=queued_ms, model_ms=100.0)
    pipeline.accept_reply(step, dataclasses.replace(reply, timings=timings), sent)
    pipeline.end_offload()


def _held_after(pipeline: DevicePipeline, index: int) -> int:
    """How many frames after ``index`` the pipeline holds back before it sends one."""
    for later in range(index + 1, index + 200):
        if pipeline.process(_frame(later)).send:
            return later - index - 1
    raise AssertionError("no frame sent")


def test_pacing_steers_the_queue_wait_toward_one_model_call():
    """With ``pacing`` 1 the hold after a reply moves by half of how much longer (or shorter)
    than one model call (100 ms) its request waited: 300 ms queued adds 0.1 s (3 frames at 30
    fps), a wait of one model call keeps it, none takes 50 ms off, and it never goes below 0 or
    above ``MAX_PACE_S``."""
    pipeline, _ = _pipeline(pacing=1.0)
    _paced_reply(pipeline, 0, queued_ms=300.0)
    assert _held_after(pipeline, 0) == 3
    _paced_reply(pipeline, 4, queued_ms=300.0)
    assert _held_after(pipeline, 4) == 6
    _paced_reply(pipeline, 11, queued_ms=100.0)
    assert _held_after(pipeline, 11) == 6
    _paced_reply(pipeline, 18, queued_ms=0.0)
    assert _held_after(pipeline, 18) == 4  # 0.2 - 0.05 s: 4.5 frames, rounded down
    for index in range(23, 26):
        _paced_reply(pipeline, index * 10, queued_ms=0.0)
    assert _held_after(pipeline, 250) == 0
    for index in range(26, 40):
        _paced_reply(pipeline, index * 100, queued_ms=5000.0)
    assert _held_after(pipeline, 3900) == MAX_PACE_S * 30
    unpaced, _ = _pipeline(pacing=0.0)
    _paced_reply(unpaced, 0, queued_ms=300.0)
    assert _held_after(unpaced, 0) == 0
    with pytest.raises(ValueError, match="pacing must be >= 0"):
        ClientConfig(pacing=-1.0)


def _reply_at(frame: Frame, width: int, height: int) -> InferReply:
    """A model's reply to ``frame``, drawn at width x height: the truth at that size."""
    small = resized_mask(frame.truth.mask(1), width, height)
    instance = Instance(class_id=1, score=0.9, box=(0.0, 0.0, 1.0, 1.0),
                        rings=mask_to_rings(small))  # fmt: skip
    return dataclasses.replace(_reply_for(frame), instances=(instance,))


@pytest.mark.parametrize(
    ("send_size", "sent"), [("model", (64, 48)), ("captured", (W, H))]
)  # fmt: skip
def test_a_frame_goes_at_the_models_input_size_and_its_reply_comes_back_at_the_cameras(
    send_size, sent
):
    pipeline, _ = _pipeline(tracker="hold", send_size=send_size)
    first = pipeline.process(_frame(0))
    pipeline.begin_offload()
    request = pipeline.encode(first, capture_time_s=0.0, now_s=0.0, model_input=(48, 64)).request
    assert (request.image.width, request.image.height) == sent
    assert request.image.regions.tiles.shape == (-(-sent[1] // 32), -(-sent[0] // 32))
    assert request.new_content_boxes == (full_frame_box(*sent),)  # the first frame: all of it
    assert request.result_size() == (W, H)  # the reply comes at the camera's size
    assert request.result_width == (W if sent != (W, H) else 0)
    pipeline.accept_reply(first, _reply_at(_frame(0), W, H), request)
    pipeline.end_offload()
    later = pipeline.process(_frame(1))
    (shown,) = later.shown
    assert shown.mask.shape == (H, W)
    truth = _frame(0).truth.mask(1)
    assert (shown.mask & truth).sum() / (shown.mask | truth).sum() > 0.95
    again = pipeline.encode(later, capture_time_s=0.0, now_s=0.0, model_input=(48, 64)).request
    (prior,) = again.priors  # the shown mask, drawn at the size sent
    x0, y0, x1, y1 = prior.box
    scale = sent[0] / W
    assert (x0, y0) == pytest.approx((20 * scale, 30 * scale), abs=1)
    assert (x1, y1) == pytest.approx((50 * scale, 60 * scale), abs=1)


def test_a_server_that_says_no_input_size_gets_the_frame_as_captured():
    pipeline, _ = _pipeline(send_size="model")
    step = pipeline.process(_frame(0))
    request = pipeline.encode(step, capture_time_s=0.0, now_s=0.0).request
    assert (request.image.width, request.image.height) == (W, H)


def test_a_reply_drawn_at_another_size_than_the_cameras_is_refused():
    pipeline, _ = _pipeline(send_size="model")
    step = pipeline.process(_frame(0))
    request = pipeline.encode(step, capture_time_s=0.0, now_s=0.0, model_input=(48, 64)).request
    unscaled = dataclasses.replace(request, result_width=0, result_height=0)  # 64 x 48
    with pytest.raises(ValueError, match="frame 0's reply is drawn at 64x48, the camera's frame"):
        pipeline.accept_reply(step, _reply_at(_frame(0), 64, 48), unscaled)


def _noisy(index: int) -> Frame:
    """``_frame`` with texture, whose coded size depends on its quality."""
    frame = _frame(index)
    noise = np.random.default_rng(index).integers(-40, 40, frame.image.shape)
    image = np.clip(frame.image.astype(np.int64) + noise, 0, 255).astype(np.uint8)
    return dataclasses.replace(frame, image=image)


def _send_auto(pipeline: DevicePipeline, frame: Frame, *, rtt_ms: float) -> InferRequest:
    """One request of ``frame`` at model input 64 x 48 and its reply after ``rtt_ms``."""
    step = pipeline.process(frame)
    pipeline.begin_offload()
    request = pipeline.encode(step, capture_time_s=0.0, now_s=0.0, model_input=(48, 64)).request
    reply = _reply_for(frame)  # decode 1 + model 5 + encode 1 ms
    if request.result_width:
        reply = _reply_at(frame, W, H)
    pipeline.accept_reply(step, reply, request)
    pipeline.answered(rtt_ms=rtt_ms, bytes_up=len(request.image.data), bytes_down=100)
    pipeline.end_offload()
    return request


def test_auto_sends_small_frames_while_a_captured_one_takes_longer_up_than_the_model():
    """``send_size`` "auto": the first frame goes small (the link is not measured yet); after a
    reply whose network time (round trip less the server's timings) is longer than its model
    call, frames stay at the model's input size; after replies over a fast link, as captured."""
    pipeline, _ = _pipeline(send_size="auto")

    def size(request: InferRequest) -> tuple[int, int]:
        return request.image.width, request.image.height

    assert size(_send_auto(pipeline, _frame(0), rtt_ms=40.0)) == (64, 48)  # 33 ms up
    assert size(_send_auto(pipeline, _frame(1), rtt_ms=8.0)) == (64, 48)
    sizes = [size(_send_auto(pipeline, _frame(index), rtt_ms=8.0)) for index in range(2, 12)]
    assert sizes[-1] == (W, H)  # 1 ms up


def test_auto_codes_a_frame_still_too_slow_to_go_up_again_at_the_thin_qualities():
    """On a link where even the small frame takes longer to go up than a model call, "auto"
    sends it at ``EncodingConfig.thin``'s qualities; on a fast one at the configured ones."""
    thin_config = ClientConfig(client_id="dev-t").encoding.thin()
    configured, _ = _pipeline(send_size="model", codec="jpeg-tiles")
    thin, _ = _pipeline(send_size="model", codec="jpeg-tiles", encoding=thin_config)
    slow, _ = _pipeline(send_size="auto", codec="jpeg-tiles")
    fast, _ = _pipeline(send_size="auto", codec="jpeg-tiles")
    for pipeline in (configured, thin, slow, fast):
        _send_auto(pipeline, _noisy(0), rtt_ms=10_000.0 if pipeline is slow else 8.0)
    later = [_send_auto(p, _noisy(1), rtt_ms=8.0) for p in (configured, thin, slow, fast)]
    coded = [len(request.image.data) for request in later]
    assert coded[1] < 0.9 * coded[0]  # the thin qualities code fewer bytes
    assert coded[2] == coded[1]  # the slow link's frame went at them
    assert later[3].image.width == W  # the fast link's frame went as captured
