"""Instance-segmentation accuracy: per-instance IoU (paper Eq. 8), mean IoU and false rate.

IoU of a predicted mask P and a ground-truth mask G is |P ∩ G| / |P ∪ G| (Eq. 8).

Shared by the evaluation and the device (whose identity matching uses the same assignment), so
it sits below both.

How one frame is scored (``match_instances``):

1. Ground-truth instances are the ids with pixels in ``truth.instance_map``. Those with fewer than
   ``min_visible_px`` pixels are *ignored*: too small to judge, neither scored nor penalised.
   The others are *scored*.
2. Predictions with an empty mask are dropped.
3. Predictions are matched to scored instances one-to-one, only within the same class, choosing
   the assignment with the largest total IoU (exact: Hungarian algorithm, not greedy). A pair with
   IoU 0 is no match.
4. Every scored instance gets the IoU of its match, or 0 when nothing matched it (a missed object
   counts as IoU 0).
5. Predictions left over are matched the same way to the ignored instances; those that overlap
   one are dropped, the rest are *false positives* (counted, not averaged into the IoU).

Over many frames (``MetricAccumulator``) every scored instance of every frame is one sample:
mean IoU is their mean, and the false rate at a threshold is the share of samples with IoU below
it (a miss is IoU 0, so always false).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from edgeis.datasets.base import GroundTruth

DEFAULT_MIN_VISIBLE_PX = 64
REPORTED_THRESHOLDS = (0.5, 0.75)
IOU_HISTOGRAM_BINS = 100  # bins of width 0.01 over [0, 1]: every reported threshold is an edge


@dataclass(frozen=True)
class Prediction:
    """One predicted instance: class id (> 0, into the source's class_names), (H, W) bool mask."""

    class_id: int
    mask: np.ndarray


@dataclass(frozen=True)
class FrameScore:
    """The result of scoring one frame.

    ious: scored ground-truth instance id -> IoU of its matched prediction (0.0 when missed).
    false_positives: predictions that matched no ground-truth instance.
    matches: scored instance id -> index (into the predictions given) of its match.
    ignored: ids of ground-truth instances too small to score.
    """

    ious: dict[int, float]
    false_positives: int
    matches: dict[int, int] = field(default_factory=dict)
    ignored: tuple[int, ...] = ()


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """IoU of two (H, W) bool masks; 0.0 when both are empty."""
    union = int(np.count_nonzero(a | b))
    return int(np.count_nonzero(a & b)) / union if union else 0.0


def max_weight_assignment(weights: np.ndarray) -> list[tuple[int, int]]:
    """One-to-one (row, column) pairs maximising the sum of ``weights`` (an (n, m) array).

    Every row is assigned when n <= m (every column when n > m). Hungarian algorithm with
    potentials, O(min(n, m)^2 max(n, m)).
    """
    weights = np.asarray(weights, np.float64)
    if weights.ndim != 2:
        raise ValueError(f"weights must be 2-D, got shape {weights.shape}")
    if weights.shape[0] > weights.shape[1]:
        return [(r, c) for c, r in max_weight_assignment(weights.T)]
    n, m = weights.shape
    if n == 0:
        return []
    cost = (weights.max() - weights).tolist()
    u = [0.0] * (n + 1)
    v = [0.0] * (m + 1)
    owner = [0] * (m + 1)  # owner[j]: row (1-based) assigned to column j, 0 = free
    way = [0] * (m + 1)
    for row in range(1, n + 1):
        owner[0] = row
        j0 = 0
        min_v = [math.inf] * (m + 1)
        used = [False] * (m + 1)
        while True:
            used[j0] = True
            i0 = owner[j0]
            delta, j1 = math.inf, 0
            costs = cost[i0 - 1]
            for j in range(1, m + 1):
                if not used[j]:
                    reduced = costs[j - 1] - u[i0] - v[j]
                    if reduced < min_v[j]:
                        min_v[j], way[j] = reduced, j0
                    if min_v[j] < delta:
                        delta, j1 = min_v[j], j
            for j in range(m + 1):
                if used[j]:
                    u[owner[j]] += delta
                    v[j] -= delta
                else:
                    min_v[j] -= delta
            j0 = j1
            if owner[j0] == 0:
                break
        while j0:
            j1 = way[j0]
            owner[j0] = owner[j1]
            j0 = j1
    return sorted((owner[j] - 1, j - 1) for j in range(1, m + 1) if owner[j])


def same_class_ious(a: Sequence[Prediction], b: Sequence[Prediction]) -> np.ndarray:
    """(len(a), len(b)) float64 mask IoUs, 0.0 wherever the classes differ."""
    weights = np.zeros((len(a), len(b)))
    for i, first in enumerate(a):
        for j, second in enumerate(b):
            if first.class_id == second.class_id:
                weights[i, j] = iou(first.mask, second.mask)
    return weights


def agreement(reference: Sequence[Prediction], predictions: Sequence[Prediction]) -> list[float]:
    """Per reference instance, the mask IoU of its one-to-one same-class match (0.0 when none)."""
    if not reference:
        return []
    weights = same_class_ious(reference, predictions)
    matched = [0.0] * len(reference)
    if len(predictions):
        for i, j in max_weight_assignment(weights):
            matched[i] = float(weights[i, j])
    return matched


def _match(ious: np.ndarray, pred_classes, gt_classes) -> list[tuple[int, int]]:
    """Same-class, positive-IoU pairs (prediction row, ground-truth column) of largest total IoU."""
    pairs = []
    for cls in set(pred_classes) & set(gt_classes):
        rows = [i for i, c in enumerate(pred_classes) if c == cls]
        cols = [j for j, c in enumerate(gt_classes) if c == cls]
        block = ious[np.ix_(rows, cols)]
        for r, c in max_weight_assignment(block):
            if block[r, c] > 0.0:
                pairs.append((rows[r], cols[c]))
    return pairs


def match_instances(
    predictions: Sequence[Prediction],
    truth: GroundTruth,
    *,
    min_visible_px: int = DEFAULT_MIN_VISIBLE_PX,
) -> FrameScore:
    """Score one frame's predictions against its ground truth (rules in the module docstring)."""
    imap = truth.instance_map
    counts = np.bincount(imap.ravel())
    present = [int(k) for k in np.nonzero(counts)[0] if k > 0]
    for k in present:
        if k not in truth.classes:
            raise ValueError(f"instance {k} is in the instance map but has no class")
    scored = [k for k in present if counts[k] >= min_visible_px]
    ignored = [k for k in present if counts[k] < min_visible_px]

    kept: list[int] = []
    for index, p in enumerate(predictions):
        if p.mask.shape != imap.shape:
            raise ValueError(
                f"prediction {index} has a mask of shape {p.mask.shape}, "
                f"the ground truth is {imap.shape}"
            )
        if p.class_id <= 0:
            raise ValueError(f"prediction {index} has class id {p.class_id}; must be > 0")
        if p.mask.any():
            kept.append(index)

    # IoU of every kept prediction with every present instance, from one bincount each.
    ids = np.array(present, dtype=np.int64)
    table = np.zeros((len(kept), len(ids)))
    for row, index in enumerate(kept):
        mask = predictions[index].mask.astype(bool, copy=False)
        inter = np.bincount(imap[mask], minlength=len(counts))[ids]
        union = int(np.count_nonzero(mask)) + counts[ids] - inter
        table[row] = inter / union
    pred_classes = [predictions[i].class_id for i in kept]
    column = {k: j for j, k in enumerate(present)}

    scored_cols = [column[k] for k in scored]
    pairs = _match(table[:, scored_cols], pred_classes, [truth.classes[k] for k in scored])
    ious = {k: 0.0 for k in scored}
    matches: dict[int, int] = {}
    matched_rows = set()
    for row, col in pairs:
        k = scored[col]
        ious[k] = float(table[row, scored_cols[col]])
        matches[k] = kept[row]
        matched_rows.add(row)

    rest = [r for r in range(len(kept)) if r not in matched_rows]
    ignored_cols = [column[k] for k in ignored]
    absorbed = _match(
        table[np.ix_(rest, ignored_cols)],
        [pred_classes[r] for r in rest],
        [truth.classes[k] for k in ignored],
    )
    return FrameScore(
        ious=ious,
        false_positives=len(rest) - len(absorbed),
        matches=matches,
        ignored=tuple(ignored),
    )


class MetricAccumulator:
    """Running totals over frames: one IoU sample per scored ground-truth instance per frame."""

    def __init__(self) -> None:
        self._ious: list[float] = []
        self.frames = 0
        self.false_positives = 0

    def add(self, score: FrameScore) -> None:
        """Add one frame's score."""
        self._ious.extend(score.ious.values())
        self.false_positives += score.false_positives
        self.frames += 1

    def merge(self, other: MetricAccumulator) -> None:
        """Add everything ``other`` has accumulated."""
        self._ious.extend(other._ious)
        self.false_positives += other.false_positives
        self.frames += other.frames

    @property
    def count(self) -> int:
        """Number of IoU samples (scored ground-truth instances over all frames)."""
        return len(self._ious)

    @property
    def ious(self) -> np.ndarray:
        """(count,) float64 every IoU sample, in the order added."""
        return np.array(self._ious, dtype=np.float64)

    @property
    def mean_iou(self) -> float:
        """Mean IoU over all samples; nan when there are none."""
        return float(np.mean(self._ious)) if self._ious else math.nan

    def false_rate(self, threshold: float) -> float:
        """Share of samples with IoU < ``threshold``; nan when there are none."""
        if not self._ious:
            return math.nan
        return float(np.mean(np.array(self._ious) < threshold))

    def summary(self) -> dict[str, float | int]:
        """frames, objects (= count), mean_iou, false_rate_50, false_rate_75, false_positives."""
        out: dict[str, float | int] = {
            "frames": self.frames,
            "objects": self.count,
            "mean_iou": self.mean_iou,
        }
        for threshold in REPORTED_THRESHOLDS:
            out[f"false_rate_{round(threshold * 100)}"] = self.false_rate(threshold)
        out["false_positives"] = self.false_positives
        return out


class RunningMetrics:
    """Mean IoU and false rates at fixed thresholds in constant memory, for unbounded runs.

    Exact like MetricAccumulator for its thresholds, but keeps only sums and counts (a device
    on an 8-hour shift scores ~5 million objects); use MetricAccumulator when the individual
    samples are wanted exactly. The IoU distribution is kept as a fixed histogram
    (``iou_histogram``: ``histogram_bins`` equal bins over [0, 1], IoU 1.0 in the last one), which
    is enough for a CDF plot; its counts sum to ``count``.
    """

    def __init__(
        self,
        thresholds: tuple[float, ...] = REPORTED_THRESHOLDS,
        histogram_bins: int = IOU_HISTOGRAM_BINS,
    ) -> None:
        if histogram_bins < 1:
            raise ValueError(f"histogram_bins must be >= 1, got {histogram_bins}")
        self.thresholds = thresholds
        self._below = dict.fromkeys(thresholds, 0)
        self._histogram = [0] * histogram_bins
        self._sum = 0.0
        self.count = 0
        self.frames = 0
        self.false_positives = 0

    def add(self, score: FrameScore) -> None:
        """Add one frame's score."""
        last_bin = len(self._histogram) - 1
        for value in score.ious.values():
            self._sum += value
            self._histogram[min(max(int(value * len(self._histogram)), 0), last_bin)] += 1
            for threshold in self.thresholds:
                self._below[threshold] += value < threshold
        self.count += len(score.ious)
        self.false_positives += score.false_positives
        self.frames += 1

    @property
    def mean_iou(self) -> float:
        """Mean IoU over all samples; nan when there are none."""
        return self._sum / self.count if self.count else math.nan

    def false_rate(self, threshold: float) -> float:
        """Share of samples with IoU < ``threshold`` (one of ``thresholds``); nan when none."""
        if threshold not in self._below:
            raise ValueError(f"threshold {threshold} not tracked; tracked: {self.thresholds}")
        return self._below[threshold] / self.count if self.count else math.nan

    @property
    def iou_histogram(self) -> tuple[int, ...]:
        """(histogram_bins,) counts of IoU samples per bin; bin k holds [k/n, (k+1)/n), the last
        one also 1.0. Sums to ``count``."""
        return tuple(self._histogram)
