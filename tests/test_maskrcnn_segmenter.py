"""The Mask R-CNN segmenter: checkpoint loading, mismatch errors, batched inference (CPU)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from edgeis.protocol import Prior as TaskPrior
from edgeis.server.segmenters import SegmentationTask
from edgeis.server.segmenters.maskrcnn import (
    CHECKPOINT_FORMAT,
    CheckpointMismatch,
    MaskRCNNConfig,
    MaskRCNNSegmenter,
    build_maskrcnn,
)

CLASSES = ("background", "box", "cylinder")


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    torch.manual_seed(0)
    model = build_maskrcnn("resnet50-fpn", len(CLASSES), min_size=128, max_size=160)
    path = tmp_path_factory.mktemp("weights") / "tiny.pt"
    torch.save(
        {
            "format": CHECKPOINT_FORMAT,
            "arch": "resnet50-fpn",
            "class_names": list(CLASSES),
            "min_size": 128,
            "max_size": 160,
            "state_dict": model.state_dict(),
        },
        path,
    )
    return path


def test_batch_inference_returns_one_list_per_frame(checkpoint):
    segmenter = MaskRCNNSegmenter(MaskRCNNConfig(weights=checkpoint, score_threshold=0.0))
    assert segmenter.class_names == CLASSES
    rng = np.random.default_rng(0)
    tasks = [
        SegmentationTask(image=rng.integers(0, 255, (96, 128, 3), dtype=np.uint8), frame_id=i)
        for i in range(2)
    ]
    results = segmenter.segment(tasks)
    assert len(results) == 2
    assert all(results)  # threshold 0: the untrained model keeps detections, so they are checked
    for detections in results:
        for d in detections:
            assert d.mask.shape == (96, 128) and d.mask.dtype == bool
            assert 0 <= d.score <= 1 and 1 <= d.class_id < len(CLASSES)


def test_missing_weights_file_is_named(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"nowhere\.pt"):
        MaskRCNNSegmenter(MaskRCNNConfig(weights=tmp_path / "nowhere.pt"))


def test_mismatched_checkpoint_names_the_parameters(checkpoint, tmp_path):
    blob = torch.load(checkpoint, weights_only=True)
    blob["class_names"] = ["background", "only-one"]  # head sized for 3 classes, names for 2
    bad = tmp_path / "bad.pt"
    torch.save(blob, bad)
    with pytest.raises(CheckpointMismatch, match=r"mis-shaped .*roi_heads\.box_predictor"):
        MaskRCNNSegmenter(MaskRCNNConfig(weights=bad))


def test_unknown_file_contents_are_rejected(tmp_path):
    path = tmp_path / "junk.pt"
    torch.save({"hello": "world"}, path)
    with pytest.raises(CheckpointMismatch, match="neither"):
        MaskRCNNSegmenter(MaskRCNNConfig(weights=path))


def test_server_resize_setting_reaches_the_model(checkpoint):
    """``[segmenter] min_size`` / ``max_size`` (or ``--min-size``) replace the checkpoint's."""
    from edgeis.server.config import server_config_from_mapping
    from edgeis.server.segmenters import build_segmenter

    config = server_config_from_mapping(
        {"segmenter": {"weights": str(checkpoint), "min_size": 96, "max_size": 120}}
    )
    segmenter = build_segmenter(config.segmenter)
    assert segmenter.model.transform.min_size == (96,)
    assert segmenter.model.transform.max_size == 120
    default = MaskRCNNSegmenter(MaskRCNNConfig(weights=checkpoint))
    assert default.model.transform.min_size == (128,) and default.model.transform.max_size == 160


def test_server_acceleration_tables_reach_the_model(checkpoint):
    """``[segmenter.acceleration]`` and its sub-tables configure the accelerated model's parts."""
    from edgeis.server.config import server_config_from_mapping
    from edgeis.server.segmenters import build_segmenter

    config = server_config_from_mapping(
        {
            "segmenter": {
                "weights": str(checkpoint),
                "accelerate": True,
                "acceleration": {
                    "placement": {"pad_cells": 2},
                    "roi_pruning": {"known_top_k": 9, "fast_nms_iou": 0.5},
                },
            }
        }
    )
    model = build_segmenter(config.segmenter).model
    assert model.rpn.placement.pad_cells == 2
    assert model.roi_heads.pruning.known_top_k == 9 and model.roi_heads.pruning.fast_nms_iou == 0.5


def test_accelerated_priors_add_the_border_strips_only_to_requests_with_regions(checkpoint):
    segmenter = MaskRCNNSegmenter(MaskRCNNConfig(weights=checkpoint, accelerate=True))
    image = np.zeros((100, 200, 3), np.uint8)
    prior = TaskPrior(instance_id=1, class_id=2, box=(50.0, 20.0, 90.0, 60.0), rings=())
    with_prior = segmenter.priors(SegmentationTask(image=image, frame_id=0, priors=(prior,)))
    assert with_prior["labels"].tolist() == [2, 0, 0, 0, 0]
    strips = [[0, 0, 20, 100], [180, 0, 200, 100], [0, 0, 200, 10], [0, 90, 200, 100]]
    assert with_prior["boxes"][1:].tolist() == strips  # 0.1 of the width, of the height
    # No region at all: the whole frame is searched, no strip narrows that.
    bare = segmenter.priors(SegmentationTask(image=image, frame_id=0))
    assert bare["boxes"].shape == (0, 4)


def test_a_frame_sent_at_the_models_input_size_is_answered_as_the_captured_one():
    """The bundled model on a synthetic frame, as captured and scaled down (bilinear, as its own
    resize) to its input size with the result asked at the captured size: the same objects,
    with the same masks but for the odd pixel."""
    import cv2

    from edgeis.datasets import open_source
    from edgeis.protocol import input_size

    torch.set_num_threads(1)
    segmenter = MaskRCNNSegmenter(MaskRCNNConfig())
    frame = open_source("synthetic:medium:seed=7:frames=4").frame(3)
    h, w = frame.image.shape[:2]
    size = input_size(w, h, *segmenter.input_sides)
    assert size == (426, 320)
    small = cv2.resize(frame.image, size, interpolation=cv2.INTER_LINEAR)
    (captured,) = segmenter.segment([SegmentationTask(image=frame.image, frame_id=0)])
    (sent,) = segmenter.segment([SegmentationTask(image=small, frame_id=0, result_size=(h, w))])
    assert len(sent) == len(captured) > 0
    for a, b in zip(sorted(captured, key=lambda d: -d.score), sorted(sent, key=lambda d: -d.score),
                    strict=True):  # fmt: skip
        assert a.class_id == b.class_id and b.mask.shape == (h, w)
        assert (a.mask & b.mask).sum() / (a.mask | b.mask).sum() > 0.97
