"""Thresholding one Mask R-CNN output: what the server returns and the evaluations score."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from edgeis.datasets import open_source
from edgeis.server.models.outputs import (
    drop_scores_below,
    outputs_to_predictions,
    threshold_output,
)
from edgeis.server.segmenters.maskrcnn import (
    MaskRCNNConfig,
    MaskRCNNSegmenter,
    default_weights_path,
)


def output_of_three() -> dict[str, torch.Tensor]:
    """Scores 0.9 (full mask), 0.8 (mask under the threshold everywhere), 0.3 (full mask)."""
    masks = torch.zeros(3, 1, 4, 5)
    masks[0, 0, 1:3, 1:4] = 0.9
    masks[1, 0] = 0.4
    masks[2, 0, :2] = 0.95
    return {
        "boxes": torch.zeros(3, 4),
        "labels": torch.tensor([2, 5, 7]),
        "scores": torch.tensor([0.9, 0.8, 0.3]),
        "masks": masks,
    }


def test_low_scores_and_empty_masks_are_dropped() -> None:
    kept = threshold_output(output_of_three(), score_threshold=0.5, mask_threshold=0.5)
    assert kept.labels.tolist() == [2]
    assert kept.labels.dtype == np.int64 and kept.scores.dtype == np.float32
    assert kept.masks.dtype == bool and kept.masks.shape == (1, 4, 5)
    assert kept.masks[0].sum() == 6
    assert np.isclose(kept.scores[0], 0.9)


def test_thresholds_move_what_is_kept() -> None:
    kept = threshold_output(output_of_three(), score_threshold=0.2, mask_threshold=0.3)
    assert kept.labels.tolist() == [2, 5, 7]
    assert kept.masks[1].all()


def test_evaluation_predictions_are_the_thresholded_output() -> None:
    predictions = outputs_to_predictions(output_of_three(), score_threshold=0.2)
    assert [p.class_id for p in predictions] == [2, 7]
    assert predictions[1].mask[:2].all() and not predictions[1].mask[2:].any()


def test_nothing_kept_gives_empty_arrays() -> None:
    kept = threshold_output(output_of_three(), score_threshold=0.95, mask_threshold=0.5)
    assert kept.labels.shape == (0,) and kept.masks.shape == (0, 4, 5)


def test_the_served_model_drops_low_scores_early_and_keeps_the_same_detections() -> None:
    segmenter = MaskRCNNSegmenter(MaskRCNNConfig(weights=default_weights_path()))
    heads = segmenter.model.roi_heads
    assert 0.4999 < heads.score_thresh < 0.5
    source = open_source("synthetic:medium:seed=7")
    images = [source.frame(i).image for i in (0, 45)]
    early = [threshold_output(o, score_threshold=0.5, mask_threshold=0.5)
             for o in segmenter.raw_outputs(images)]  # fmt: skip
    heads.score_thresh = 0.05  # torchvision's own
    late_raw = segmenter.raw_outputs(images)
    late = [threshold_output(o, score_threshold=0.5, mask_threshold=0.5) for o in late_raw]
    # The check means something: the stock threshold let more detections through the mask head.
    assert sum(len(o["scores"]) for o in late_raw) > sum(len(e.scores) for e in early)
    for a, b in zip(early, late, strict=True):
        assert a.labels.tolist() == b.labels.tolist()
        assert np.allclose(a.scores, b.scores)
        assert np.array_equal(a.masks, b.masks)


def test_dropping_scores_needs_roi_heads() -> None:
    with pytest.raises(TypeError, match="no torchvision RoIHeads"):
        drop_scores_below(torch.nn.Linear(2, 2), 0.5)
