"""The model shipped inside the package: the default segmenter, offline, out of the box."""

from __future__ import annotations

import torch

from edgeis.server.config import SegmenterConfig
from edgeis.server.models.resize import BUNDLED_INPUT_SIDES
from edgeis.server.segmenters import build_segmenter
from edgeis.server.segmenters.maskrcnn import default_weights_path, read_checkpoint
from edgeis.training.evaluate import score_segmenter


def test_the_bundled_checkpoint_is_small_and_names_its_architecture():
    path = default_weights_path()
    assert path.is_file() and path.stat().st_size <= 25 * 1024 * 1024
    checkpoint = read_checkpoint(path, None)
    assert checkpoint.arch == "compact-fpn"
    assert checkpoint.class_names == SegmenterConfig().oracle_class_names
    # what the oracle, standing for this model, and the simulated edges say they resize to
    assert (checkpoint.min_size, checkpoint.max_size) == BUNDLED_INPUT_SIDES


def test_the_default_segmenter_segments_held_out_scenes():
    torch.set_num_threads(1)
    segmenter = build_segmenter(SegmenterConfig())  # no weights given: the bundled model
    assert segmenter.input_sides == BUNDLED_INPUT_SIDES  # what its HelloReply says
    specs = [f"synthetic:easy:seed={seed}" for seed in (11, 12)]  # held out (below 1000)
    summary = score_segmenter(segmenter, specs, (100, 400))
    assert summary["objects"] >= 4
    assert summary["mean_iou"] > 0.7, summary  # a trained model; an untrained one scores ~0


def test_a_bfloat16_backbone_segments_as_the_float32_one():
    torch.set_num_threads(1)
    specs = [f"synthetic:medium:seed={seed}" for seed in (13, 14)]  # held out (below 1000)
    frames = (100, 400)
    full = score_segmenter(build_segmenter(SegmenterConfig()), specs, frames)
    bf16 = score_segmenter(build_segmenter(SegmenterConfig(backbone_bf16=True)), specs, frames)
    assert bf16["objects"] == full["objects"] >= 8
    assert bf16["mean_iou"] > 0.7 and abs(bf16["mean_iou"] - full["mean_iou"]) < 0.02, (full, bf16)
