"""What the device sends: region layout, region codec, priors and new-content boxes."""

from __future__ import annotations

import time

import numpy as np
import pytest

from edgeis.camera import CameraIntrinsics
from edgeis.client.config import ClientConfig
from edgeis.client.device import DeviceClient
from edgeis.client.edge import EdgeStub
from edgeis.client.interfaces import TrackedMask
from edgeis.client.keyframes import KeyframeSignals, ObjectSignal
from edgeis.client.pipeline import FrameStep
from edgeis.datasets import Frame, GroundTruth
from edgeis.encoding.decoders import decode_image
from edgeis.masks import rings_to_mask
from edgeis.protocol import TileClass
from edgeis.server.config import ServerConfig
from edgeis.server.segmenters import Detection
from edgeis.server.service import SegmentationServer
from edgeis.transport import MemoryNetwork, ZenohSettings
from tests.helpers import free_endpoint

H, W = 96, 128


class TexturedSquare:
    """A noisy frame with one 'box' square moving 1 px right per frame."""

    ref = "test:textured-square"
    fps = 30.0
    class_names = ("background", "box")
    intrinsics = CameraIntrinsics(fx=100, fy=100, cx=64, cy=48, width=W, height=H)

    def __len__(self) -> int:
        return 600

    def frame(self, index: int) -> Frame:
        rng = np.random.default_rng(0)
        image = rng.integers(40, 140, (H, W, 3), dtype=np.uint8)
        imap = np.zeros((H, W), np.int32)
        x = 20 + index % 60
        imap[30:60, x : x + 30] = 1
        image[imap == 1] = 220
        truth = GroundTruth(instance_map=imap, classes={1: 1})
        return Frame(index=index, time_s=index / self.fps, image=image, truth=truth)


class TruthSegmenter:
    """Answers with the scene's ground truth; records the priors each task arrived with."""

    name = "truth"
    class_names = TexturedSquare.class_names
    input_sides = (0, 0)

    def __init__(self) -> None:
        self.priors: list[tuple] = []

    def segment(self, tasks):
        time.sleep(0.05)
        self.priors += [t.priors for t in tasks]
        scene = TexturedSquare()
        return [
            [Detection(class_id=1, score=1.0, mask=scene.frame(t.frame_id).truth.mask(1))]
            for t in tasks
        ]


async def test_requests_carry_layout_region_codec_and_priors(monkeypatch):
    sent = []
    original = EdgeStub.infer

    async def recording_infer(self, server_id, request, *, timeout_s=None):
        sent.append(request)
        return await original(self, server_id, request, timeout_s=timeout_s)

    monkeypatch.setattr(EdgeStub, "infer", recording_infer)
    network = MemoryNetwork()
    segmenter = TruthSegmenter()
    server = SegmentationServer(ServerConfig(server_id="edge-r"), segmenter, connector=network.open)
    await server.start()
    try:
        config = ClientConfig(client_id="dev-r", codec="jpeg-tiles")
        device = DeviceClient(config, source=TexturedSquare(), connector=network.open)
        report = await device.run(1.0)
    finally:
        await server.close()
    assert report.offloads_answered >= 3
    assert all(r.image.codec == "jpeg-tiles" and r.image.regions is not None for r in sent)
    assert not sent[0].priors  # nothing was shown before the first reply
    later = [r for r in sent[1:] if r.priors]
    assert later, "no request carried the shown object as a prior"
    for request in later:
        (prior,) = request.priors
        assert prior.class_id == 1
        shown = rings_to_mask(prior.rings, H, W)
        assert 600 <= shown.sum() <= 1200  # the 30 x 30 square
        tiles = request.image.regions.tiles
        row, col = 45 // 32, int(np.mean(prior.box[0::2])) // 32
        assert tiles[row, col] == TileClass.DYNAMIC_OBJECT  # the hold tracker knows no statics
    assert any(len(p) == 1 for p in segmenter.priors)  # priors reached the segmenter


def test_prepare_partitions_by_signals_and_sends_new_content_boxes():
    config = ClientConfig(
        client_id="dev-p", zenoh=ZenohSettings.for_client(free_endpoint()), codec="jpeg-tiles"
    )
    device = DeviceClient(config, source=TexturedSquare())
    frame = TexturedSquare().frame(0)
    static = TrackedMask(
        instance_id=4, class_id=1, score=1.0, mask=frame.truth.mask(1), source_frame=0,
        method="vo",
    )  # fmt: skip
    new_points = np.array([[110.0, 80.0], [112.0, 84.0], [105.0, 88.0]], np.float32)
    signals = KeyframeSignals(
        has_edge_result=True,
        new_content_share=0.3,
        new_content_xy=new_points,
        objects=(ObjectSignal(instance_id=4, pose_change=0.0, confidence=1.0, dynamic=False),),
    )
    step = FrameStep(frame=frame, shown=[static], signals=signals)
    offload = device.pipeline.encode(step, capture_time_s=1.0, now_s=0.0).request
    tiles = offload.image.regions.tiles
    assert tiles.shape == (3, 4)
    assert tiles[1, 1] == TileClass.STATIC_OBJECT and TileClass.DYNAMIC_OBJECT not in tiles
    assert tiles[2, 3] == TileClass.NEW_CONTENT
    assert offload.new_content_boxes and offload.new_content_boxes[0][2] == W
    (prior,) = offload.priors
    assert prior.instance_id == 4 and prior.box == (20.0, 30.0, 50.0, 60.0)
    assert decode_image(offload.image).shape == (H, W, 3)
    device._executor.shutdown()


@pytest.mark.parametrize("policy", ["best-effort", "keyframe"])
def test_device_builds_the_configured_policy(policy):
    config = ClientConfig(
        client_id="dev-k", zenoh=ZenohSettings.for_client(free_endpoint()), policy=policy,
        max_in_flight=2,
    )  # fmt: skip
    device = DeviceClient(config, source=TexturedSquare())
    assert device.policy.name == policy and device.policy.max_in_flight == 2
    device._executor.shutdown()
