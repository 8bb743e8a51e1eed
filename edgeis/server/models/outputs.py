"""One torchvision Mask R-CNN output, thresholded: what the server returns and what every
evaluation scores (one place, so the two cannot drift apart)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from edgeis.scoring import Prediction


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


def outputs_to_predictions(
    output: dict[str, torch.Tensor], *, score_threshold: float = 0.5, mask_threshold: float = 0.5
) -> list[Prediction]:
    """One torchvision output dict -> predictions with (H, W) bool masks, empty masks dropped
    (``threshold_output``, as the server's segmenter keeps them), for ``edgeis.scoring``."""
    kept = threshold_output(output, score_threshold=score_threshold, mask_threshold=mask_threshold)
    return [Prediction(int(c), m) for c, m in zip(kept.labels, kept.masks, strict=True)]


def drop_scores_below(model: torch.nn.Module, score_threshold: float) -> None:
    """Make torchvision Mask R-CNN ``model`` drop the detections scoring under
    ``score_threshold`` itself, before its mask head and the pasting of masks into the image,
    instead of at torchvision's 0.05 and then in ``threshold_output``.

    The detections kept are the same: non-maximum suppression lets a box suppress only boxes
    that score lower, and the per-image cap keeps the highest-scoring ones. (torchvision keeps
    scores above its threshold, ``threshold_output`` those at least at it: the model's is set
    one float step under.) With the bundled model on ``synthetic:medium`` frames this took 5
    instead of 9 detections a frame through the mask head and the paste, and a frame from 132
    to 123 ms on one core (median of 24).
    """
    roi_heads = getattr(model, "roi_heads", None)
    if roi_heads is None or not hasattr(roi_heads, "score_thresh"):
        raise TypeError(f"{type(model).__name__} has no torchvision RoIHeads to set a score on")
    roi_heads.score_thresh = float(np.nextafter(score_threshold, -np.inf))
