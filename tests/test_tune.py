"""Threshold calibration on validation scenes (``python -m edgeis.training.tune``)."""

from __future__ import annotations

import math

import pytest
import torch

from edgeis.datasets import open_source
from edgeis.server.segmenters.maskrcnn import (
    MaskRCNNConfig,
    MaskRCNNSegmenter,
    default_weights_path,
)
from edgeis.training.evaluate import main as evaluate_main
from edgeis.training.evaluate import scene_specs, spread_frames
from edgeis.training.tune import main, sweep


def test_sweep_scores_every_setting_on_the_same_outputs() -> None:
    torch.set_num_threads(1)
    segmenter = MaskRCNNSegmenter(MaskRCNNConfig(weights=default_weights_path()))
    frame = open_source("synthetic:easy:seed=101").frame(300)
    rows = sweep(segmenter, [(frame.image, frame.truth)], [0.5, 0.7], [0.5], [0.3, 0.5, 0.9])
    assert [(r["box_nms"], r["score_threshold"]) for r in rows] == [
        (n, s) for n in (0.5, 0.7) for s in (0.3, 0.5, 0.9)
    ]
    for nms in (0.5, 0.7):
        by_score = [r for r in rows if r["box_nms"] == nms]
        positives = [r["false_positives"] for r in by_score]
        assert positives == sorted(positives, reverse=True)  # a higher bar keeps fewer
        assert by_score[0]["mean_iou"] >= by_score[-1]["mean_iou"] - 1e-9
    assert all(r["objects"] == rows[0]["objects"] > 0 for r in rows)
    # The served model drops scores under 0.5 early: the sweep still sees those down to 0.3.
    assert by_score[0]["false_positives"] > by_score[1]["false_positives"]
    assert segmenter.model.roi_heads.nms_thresh == 0.5  # restored
    assert 0.4999 < segmenter.model.roi_heads.score_thresh < 0.5


def test_sweep_over_resizes_runs_the_model_at_each_and_restores_its_own() -> None:
    torch.set_num_threads(1)
    segmenter = MaskRCNNSegmenter(MaskRCNNConfig(weights=default_weights_path()))
    transform = segmenter.model.transform
    own = (transform.min_size[0], transform.max_size)
    frame = open_source("synthetic:easy:seed=101").frame(300)
    scenes = [(frame.image, frame.truth)]
    rows = sweep(segmenter, scenes, [0.5], [0.5], [0.5], sizes=[96, own[0]])
    assert [(r["min_size"], r["max_size"]) for r in rows] == [
        (96, math.ceil(96 * own[1] / own[0])),
        own,
    ]
    (default,) = sweep(segmenter, scenes, [0.5], [0.5], [0.5])
    assert default == rows[1]  # the model's own resize, swept or not
    assert rows[0]["mean_iou"] < rows[1]["mean_iou"]  # 96 px loses the small objects
    assert (transform.min_size[0], transform.max_size) == own  # restored


def test_scene_specs_refuse_training_seeds() -> None:
    assert len(scene_specs("100-101")) == 6
    assert spread_frames(3) == [150, 450, 750]
    with pytest.raises(SystemExit, match="held-out seeds"):
        scene_specs("999-1000")
    with pytest.raises(SystemExit, match="FIRST-LAST"):
        scene_specs("7")
    with pytest.raises(SystemExit, match="--frames 0"):
        main(["--weights", str(default_weights_path()), "--frames", "0"])
    with pytest.raises(SystemExit, match="--min-size 10"):
        evaluate_main(["--weights", str(default_weights_path()), "--min-size", "10"])
    with pytest.raises(SystemExit):  # argparse: sizes are integers
        main(["--weights", str(default_weights_path()), "--sizes", "256,x"])


def test_scene_specs_of_some_presets() -> None:
    specs = scene_specs("100-101", ["hard"])
    assert len(specs) == 2 and all(s.startswith("synthetic:hard:seed=10") for s in specs)
    assert set(scene_specs("100-101", ["easy", "hard"])) < set(scene_specs("100-101"))
    with pytest.raises(SystemExit, match="--presets"):
        scene_specs("100-101", ["medium", "nightmare"])
