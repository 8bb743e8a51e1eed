"""One torchvision Mask R-CNN output, thresholded: what the server returns and what every
evaluation scores (one place, so the two cannot drift apart)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch


@dataclass(frozen=True)
class ThresholdedOutput:
    """N kept detections: (N,) int64 labels, (N,) float32 scores, (N, H, W) bool masks."""

    labels: np.ndarray
    scores: np.ndarray
    masks: np.ndarray


def threshold_output(
    output: dict[str, torch.Tensor], *, score_threshold: float, mask_threshold: float
) -> ThresholdedOutput:
    """The detections of one output dict (``boxes``, ``labels``, ``scores``, ``masks`` (N, 1,
    H, W) probabilities) scoring at least ``score_threshold``, masks as probabilities >=
    ``mask_threshold``; a detection whose mask is then empty is dropped."""
    keep = output["scores"] >= score_threshold
    masks = (output["masks"][keep, 0] >= mask_threshold).cpu().numpy()
    labels = output["labels"][keep].cpu().numpy().astype(np.int64)
    scores = output["scores"][keep].float().cpu().numpy()
    shown = masks.any(axis=(1, 2))
    return ThresholdedOutput(labels=labels[shown], scores=scores[shown], masks=masks[shown])
