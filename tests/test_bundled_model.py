"""The model shipped inside the package: the default segmenter, offline, out of the box."""

from __future__ import annotations

import torch

from edgeis.datasets import open_source
from edgeis.evaluation.metrics import MetricAccumulator, Prediction, match_instances
from edgeis.server.config import SegmenterConfig
from edgeis.server.segmenters import SegmentationTask, build_segmenter
from edgeis.server.segmenters.maskrcnn import default_weights_path, read_checkpoint


def test_the_bundled_checkpoint_is_small_and_names_its_architecture():
    path = default_weights_path()
    assert path.is_file() and path.stat().st_size <= 25 * 1024 * 1024
    checkpoint = read_checkpoint(path, None)
    assert checkpoint.arch == "compact-fpn"
    assert checkpoint.class_names == SegmenterConfig().oracle_class_names


def test_the_default_segmenter_segments_held_out_scenes():
    torch.set_num_threads(1)
    segmenter = build_segmenter(SegmenterConfig())  # no weights given: the bundled model
    accumulator = MetricAccumulator()
    for seed in (11, 12):  # held-out seeds (below 1000), not the training ones
        source = open_source(f"synthetic:easy:seed={seed}")
        for index in (100, 400):
            frame = source.frame(index)
            task = SegmentationTask(image=frame.image, frame_id=index)
            (found,) = segmenter.segment([task])
            predictions = [Prediction(d.class_id, d.mask) for d in found]
            accumulator.add(match_instances(predictions, frame.truth))
    summary = accumulator.summary()
    assert summary["objects"] >= 4
    assert summary["mean_iou"] > 0.7, summary  # a trained model; an untrained one scores ~0
