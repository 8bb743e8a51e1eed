"""Compact Mask R-CNN checkpoints: export, load through the segmenter's loader, mismatch errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from edgeis.server.models.compact import build_compact_maskrcnn
from edgeis.server.segmenters.base import SegmentationTask
from edgeis.server.segmenters.maskrcnn import (
    CheckpointMismatch,
    MaskRCNNConfig,
    MaskRCNNSegmenter,
    build_maskrcnn,
    load_state,
    read_checkpoint,
)
from edgeis.training.checkpoint import export_segmenter_checkpoint

CLASSES = ("background", "box", "cylinder")


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, torch.nn.Module]:
    torch.manual_seed(0)
    model = build_compact_maskrcnn(len(CLASSES), min_size=100, max_size=160)
    path = tmp_path_factory.mktemp("ckpt") / "tiny.pt"
    export_segmenter_checkpoint(
        model, path, arch="compact-fpn", class_names=CLASSES, min_size=100, max_size=160
    )
    return path, model


def test_state_dict_round_trips_through_the_loader(checkpoint) -> None:
    path, model = checkpoint
    read = read_checkpoint(path, None)
    assert (read.arch, read.class_names, read.min_size, read.max_size) == (
        "compact-fpn",
        CLASSES,
        100,
        160,
    )
    fresh = build_maskrcnn("compact-fpn", len(CLASSES), min_size=100, max_size=160)
    load_state(fresh, read.state_dict, str(path))
    for key, value in model.state_dict().items():
        loaded = fresh.state_dict()[key]
        assert loaded.dtype == value.dtype, key
        expected = value.half().to(value.dtype) if value.is_floating_point() else value
        assert torch.equal(loaded, expected), key


def test_segmenter_loads_the_checkpoint_and_segments(checkpoint) -> None:
    path, _ = checkpoint
    segmenter = MaskRCNNSegmenter(
        MaskRCNNConfig(weights=path, arch="compact-fpn", score_threshold=0.0)
    )
    assert segmenter.class_names == CLASSES
    image = np.random.default_rng(0).integers(0, 255, (120, 160, 3), dtype=np.uint8)
    (detections,) = segmenter.segment([SegmentationTask(image=image, frame_id=0)])
    assert detections  # threshold 0: there are detections to check
    for detection in detections:
        assert detection.mask.shape == (120, 160) and detection.mask.dtype == bool


def test_mismatched_checkpoint_fails_with_its_message(checkpoint) -> None:
    path, _ = checkpoint
    other = build_maskrcnn("compact-fpn", 5, min_size=100, max_size=160)
    with pytest.raises(CheckpointMismatch, match=r"mis-shaped .*roi_heads\.box_predictor"):
        load_state(other, read_checkpoint(path, None).state_dict, str(path))
    with pytest.raises(CheckpointMismatch, match="holds a 'compact-fpn' model, not 'resnet50-fpn'"):
        read_checkpoint(path, "resnet50-fpn")


def test_accelerated_segmenter_uses_each_tasks_priors(checkpoint) -> None:
    from edgeis.protocol import Prior

    path, _ = checkpoint
    segmenter = MaskRCNNSegmenter(
        MaskRCNNConfig(weights=path, arch="compact-fpn", score_threshold=0.0, accelerate=True)
    )
    image = np.random.default_rng(1).integers(0, 255, (120, 160, 3), dtype=np.uint8)
    ring = np.array([[10, 10], [50, 10], [50, 60]], np.int32)
    prior = Prior(instance_id=1, class_id=1, box=(10.0, 10.0, 50.0, 60.0), rings=(ring,))
    tasks = [
        SegmentationTask(image=image, frame_id=0, priors=(prior,)),
        SegmentationTask(image=image, frame_id=1, new_content_boxes=((80.0, 20.0, 150.0, 90.0),)),
        SegmentationTask(image=image, frame_id=2),
    ]
    model = segmenter.model
    given: list = []
    forward = model.forward

    def recording(images, targets=None):
        given.append(targets)
        return forward(images, targets)

    model.forward = recording  # what the model is handed, per image, where targets go
    results = segmenter.segment(tasks)
    assert len(results) == 3
    for detections in results:
        assert all(d.mask.shape == (120, 160) for d in detections)
    (priors,) = given
    known, new, none = priors
    borders = [[0.0, 0.0, 16.0, 120.0], [144.0, 0.0, 160.0, 120.0], [0.0, 0.0, 160.0, 12.0],
               [0.0, 108.0, 160.0, 120.0]]  # each request with regions gets them  # fmt: skip
    assert known["boxes"].tolist() == [[10.0, 10.0, 50.0, 60.0], *borders]
    assert known["labels"].tolist() == [1, 0, 0, 0, 0]
    assert new["boxes"].tolist() == [[80.0, 20.0, 150.0, 90.0], *borders]
    assert int(new["labels"][0]) != 1  # a new-content box has no known class
    assert len(none["boxes"]) == 0  # no priors: the full-frame search
