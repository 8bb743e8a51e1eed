"""Thresholding one Mask R-CNN output: what the server returns and the evaluations score."""

from __future__ import annotations

import numpy as np
import torch

from edgeis.server.models.outputs import threshold_output
from edgeis.training.evaluate import outputs_to_predictions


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
