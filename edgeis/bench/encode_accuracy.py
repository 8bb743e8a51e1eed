"""How much a codec costs the segmentation: IoU measured on decoded frames.

Two measures, both named in the bench's output:

* ``ModelAccuracy`` (weights given): a Mask R-CNN segments the decoded frame; ``iou`` is the
  mean mask IoU against ground truth (``edgeis.scoring``), and ``iou_vs_uncompressed``
  the mean IoU of each detection on the uncompressed frame to its one-to-one same-class match on
  the decoded frame (a paired measure: it moves only with what the codec changed).
* ``GrabCutAgreement`` (no weights): a model-free stand-in. GrabCut (OpenCV, 2 iterations)
  re-draws the boundary of each of the 4 largest ground-truth objects (>= 400 px) within a 6 px
  band around its mask, on the decoded and on the uncompressed frame; ``iou`` is the mean IoU
  between the two. It says how far the codec moves a colour-and-edge segmentation of the
  objects' boundaries, not how accurate a trained model would be.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from edgeis.datasets import GroundTruth
from edgeis.masks import resized_mask
from edgeis.scoring import (
    MetricAccumulator,
    Prediction,
    agreement,
    iou,
    match_instances,
)
from edgeis.server.models.resize import BUNDLED_INPUT_SIDES

GRABCUT_MIN_PX = 400
GRABCUT_BAND_PX = 6
GRABCUT_CONTEXT_PX = 8
GRABCUT_ITERATIONS = 2
GRABCUT_MAX_OBJECTS = 4  # the largest objects of a frame


@dataclass
class Tally:
    """Running IoU samples of one codec: against ground truth and against the uncompressed."""

    vs_truth: MetricAccumulator = field(default_factory=MetricAccumulator)
    vs_uncompressed: list[float] = field(default_factory=list)

    def summary(self) -> dict[str, float]:
        """``iou`` (nan when there were no samples) and ``iou_vs_uncompressed``."""
        truth = self.vs_truth.mean_iou if self.vs_truth.count else float("nan")
        paired = float(np.mean(self.vs_uncompressed)) if self.vs_uncompressed else float("nan")
        return {"iou": truth, "iou_vs_uncompressed": paired}


class ModelAccuracy:
    """Mask R-CNN IoU on decoded frames (see the module docstring)."""

    def __init__(self, weights: Path, *, device: str = "cpu") -> None:
        from edgeis.server.segmenters.maskrcnn import MaskRCNNConfig, MaskRCNNSegmenter

        self.segmenter = MaskRCNNSegmenter(MaskRCNNConfig(weights=weights, device=device))
        self.name = f"mask IoU vs ground truth of Mask R-CNN {weights} on the decoded frame"

    @property
    def input_sides(self) -> tuple[int, int]:
        """The model's input resize (``HelloReply.input_min_side``, ``input_max_side``)."""
        return self.segmenter.input_sides

    def predict(self, image: np.ndarray, shape: tuple[int, int] | None = None) -> list[Prediction]:
        """Detections on an (H, W, 3) uint8 BGR image, their masks drawn at ``shape`` (H, W)
        when given (a frame sent smaller than captured asks for its result at that size)."""
        from edgeis.server.segmenters import SegmentationTask

        task = SegmentationTask(image=image, frame_id=0, result_size=shape)
        found = self.segmenter.segment([task])[0]
        return [Prediction(class_id=d.class_id, mask=d.mask) for d in found]

    def reference(self, image: np.ndarray, truth: GroundTruth | None) -> list[Prediction]:
        """What is compared against on the uncompressed frame."""
        return self.predict(image)

    def score(
        self,
        tally: Tally,
        decoded: np.ndarray,
        truth: GroundTruth | None,
        reference: list[Prediction],
        shape: tuple[int, int] | None = None,
    ) -> None:
        """Add one decoded frame's samples to ``tally`` (``shape``: the captured (H, W) its
        masks are drawn at, for a frame sent smaller)."""
        predictions = self.predict(decoded, shape)
        if truth is not None:
            tally.vs_truth.add(match_instances(predictions, truth))
        tally.vs_uncompressed += agreement(reference, predictions)

    @staticmethod
    def summary(tally: Tally) -> dict[str, float]:
        """``iou`` against ground truth, ``iou_vs_uncompressed`` paired."""
        return tally.summary()


def grabcut_refine(image: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(H, W) bool GrabCut segmentation of ``image`` around the (H, W) bool seed ``mask``: pixels
    farther than GRABCUT_BAND_PX inside it are sure foreground, farther outside sure background,
    the band between is left to GrabCut (its colour models and edges decide the boundary)."""
    height, width = mask.shape
    ys, xs = np.nonzero(mask)
    pad = GRABCUT_BAND_PX + GRABCUT_CONTEXT_PX
    x0, y0 = max(0, int(xs.min()) - pad), max(0, int(ys.min()) - pad)
    x1, y1 = min(width, int(xs.max()) + 1 + pad), min(height, int(ys.max()) + 1 + pad)
    crop = np.ascontiguousarray(image[y0:y1, x0:x1])
    seed = mask[y0:y1, x0:x1].astype(np.uint8)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * GRABCUT_BAND_PX + 1,) * 2)
    labels = np.full(seed.shape, cv2.GC_BGD, np.uint8)
    labels[cv2.dilate(seed, kernel) > 0] = cv2.GC_PR_BGD
    labels[seed > 0] = cv2.GC_PR_FGD
    labels[cv2.erode(seed, kernel) > 0] = cv2.GC_FGD
    cv2.setRNGSeed(0)  # GrabCut's k-means start draws from OpenCV's global generator
    cv2.grabCut(
        crop, labels, None, np.zeros((1, 65)), np.zeros((1, 65)), GRABCUT_ITERATIONS,
        cv2.GC_INIT_WITH_MASK,
    )  # fmt: skip
    out = np.zeros((height, width), bool)
    out[y0:y1, x0:x1] = (labels == cv2.GC_FGD) | (labels == cv2.GC_PR_FGD)
    return out


def grabcut_objects(truth: GroundTruth) -> list[np.ndarray]:
    """(H, W) bool masks of the GRABCUT_MAX_OBJECTS largest objects of >= GRABCUT_MIN_PX."""
    counts = np.bincount(truth.instance_map.ravel())
    ids = sorted(truth.visible_ids(GRABCUT_MIN_PX), key=lambda k: -counts[k])
    return [truth.mask(k) for k in ids[:GRABCUT_MAX_OBJECTS]]


def _at(mask: np.ndarray, shape: tuple[int, int] | None) -> np.ndarray:
    return mask if shape is None else resized_mask(mask, shape[1], shape[0])


class GrabCutAgreement:
    """Model-free stand-in (see the module docstring); needs ground-truth boxes."""

    input_sides = BUNDLED_INPUT_SIDES  # frames sent at the model's size: the bundled model's

    name = (
        "GrabCut agreement: IoU of GrabCut (seeded by the ground-truth mask, 6 px band) on the "
        "decoded frame vs on the uncompressed frame (no model weights given)"
    )

    def reference(self, image: np.ndarray, truth: GroundTruth | None) -> list[Prediction]:
        """GrabCut of each chosen object on the uncompressed frame."""
        if truth is None:
            return []
        return [Prediction(1, grabcut_refine(image, m)) for m in grabcut_objects(truth)]

    def score(
        self,
        tally: Tally,
        decoded: np.ndarray,
        truth: GroundTruth | None,
        reference: list[Prediction],
        shape: tuple[int, int] | None = None,
    ) -> None:
        if truth is None:
            return
        height, width = decoded.shape[:2]
        for ref, seed in zip(reference, grabcut_objects(truth), strict=True):
            found = grabcut_refine(decoded, resized_mask(seed, width, height))
            tally.vs_uncompressed.append(iou(ref.mask, _at(found, shape)))

    @staticmethod
    def summary(tally: Tally) -> dict[str, float]:
        paired = tally.summary()["iou_vs_uncompressed"]
        return {"iou": paired, "iou_vs_uncompressed": paired}
