"""IoU, instance matching and accumulated metrics on hand-computed cases."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from edgeis.datasets import GroundTruth
from edgeis.scoring import (
    FrameScore,
    MetricAccumulator,
    Prediction,
    iou,
    match_instances,
    max_weight_assignment,
)


def strip(width: int, cols: range) -> np.ndarray:
    """(1, width) bool mask over ``cols``."""
    m = np.zeros((1, width), bool)
    m[0, list(cols)] = True
    return m


def truth_of(instance_map: np.ndarray, classes: dict[int, int]) -> GroundTruth:
    return GroundTruth(instance_map=instance_map.astype(np.int32), classes=classes)


def block_truth() -> GroundTruth:
    """8x8 frame: instance 1 (class 1) in rows 0-3 x cols 0-3, instance 2 (class 2) rows 4-7 x
    cols 4-7."""
    imap = np.zeros((8, 8), np.int32)
    imap[0:4, 0:4] = 1
    imap[4:8, 4:8] = 2
    return truth_of(imap, {1: 1, 2: 2})


def box_mask(rows: slice, cols: slice, shape=(8, 8)) -> np.ndarray:
    m = np.zeros(shape, bool)
    m[rows, cols] = True
    return m


def test_iou_of_small_arrays():
    a = box_mask(slice(0, 4), slice(0, 4))
    b = box_mask(slice(0, 4), slice(2, 6))
    assert iou(a, b) == pytest.approx(8 / 24)  # 8 shared of 24 covered
    assert iou(a, a) == 1.0
    assert iou(a, ~a) == 0.0
    assert iou(np.zeros((2, 2), bool), np.zeros((2, 2), bool)) == 0.0


def test_exact_iou_per_instance():
    truth = block_truth()
    predictions = [
        Prediction(1, box_mask(slice(0, 4), slice(2, 6))),  # 8 / 24 with instance 1
        Prediction(2, box_mask(slice(4, 8), slice(4, 8))),  # perfect on instance 2
    ]
    score = match_instances(predictions, truth, min_visible_px=1)
    assert score.ious == {1: pytest.approx(1 / 3), 2: 1.0}
    assert score.false_positives == 0
    assert score.matches == {1: 0, 2: 1}


def test_class_must_match():
    truth = block_truth()
    wrong_class = Prediction(2, box_mask(slice(0, 4), slice(0, 4)))  # instance 1's pixels, class 2
    score = match_instances([wrong_class], truth, min_visible_px=1)
    assert score.ious == {1: 0.0, 2: 0.0}
    assert score.false_positives == 1


def test_missed_object_counts_as_zero():
    truth = block_truth()
    score = match_instances([Prediction(2, truth.mask(2))], truth, min_visible_px=1)
    assert score.ious == {1: 0.0, 2: 1.0}
    acc = MetricAccumulator()
    acc.add(score)
    assert acc.mean_iou == 0.5
    assert acc.false_rate(0.5) == 0.5 and acc.false_rate(0.75) == 0.5


def test_false_positives_are_counted_not_averaged():
    truth = block_truth()
    predictions = [
        Prediction(1, truth.mask(1)),
        Prediction(2, truth.mask(2)),
        Prediction(1, box_mask(slice(4, 8), slice(0, 2))),  # on background
        Prediction(2, box_mask(slice(0, 2), slice(0, 2))),  # on instance 1 but class 2
        Prediction(1, truth.mask(1)),  # a duplicate: one-to-one, so the copy is a false positive
        Prediction(1, np.zeros((8, 8), bool)),  # empty masks are dropped, not counted
    ]
    score = match_instances(predictions, truth, min_visible_px=1)
    assert score.ious == {1: 1.0, 2: 1.0}
    assert score.false_positives == 3


def test_tiny_ground_truth_is_ignored_and_does_not_make_false_positives():
    imap = np.zeros((20, 20), np.int32)
    imap[0:10, 0:10] = 1  # 100 px: scored
    imap[15:18, 15:18] = 2  # 9 px: ignored at the default 64 px
    truth = truth_of(imap, {1: 1, 2: 1})
    on_tiny = Prediction(1, imap == 2)
    elsewhere = Prediction(1, box_mask(slice(12, 14), slice(0, 5), (20, 20)))
    score = match_instances([on_tiny, elsewhere], truth)
    assert score.ious == {1: 0.0}
    assert score.ignored == (2,)
    assert score.false_positives == 1  # only the one on background
    assert match_instances([on_tiny], truth, min_visible_px=9).ious == {1: 0.0, 2: 1.0}


def test_optimal_assignment_beats_greedy():
    # A = cols 0-9, B = cols 10-19, same class. P1 = cols 4-13, P2 = cols 0-3.
    # IoU: P1-A 6/14 = 0.43 (the largest), P1-B 4/16 = 0.25, P2-A 4/10 = 0.4, P2-B 0.
    # Greedy takes P1-A and leaves B unmatched (total 0.43); the best assignment is
    # P1-B + P2-A (total 0.65).
    imap = np.zeros((1, 20), np.int32)
    imap[0, :10], imap[0, 10:] = 1, 2
    truth = truth_of(imap, {1: 3, 2: 3})
    p1, p2 = Prediction(3, strip(20, range(4, 14))), Prediction(3, strip(20, range(0, 4)))
    score = match_instances([p1, p2], truth, min_visible_px=1)
    assert score.ious == {1: pytest.approx(0.4), 2: pytest.approx(0.25)}
    assert score.matches == {1: 1, 2: 0}
    assert score.false_positives == 0


def brute_force_best(w: np.ndarray) -> float:
    """Largest total weight of a one-to-one assignment, by trying every permutation."""
    n, m = w.shape
    if n <= m:
        return max(
            sum(w[r, c] for r, c in enumerate(cols)) for cols in itertools.permutations(range(m), n)
        )
    return max(
        sum(w[r, c] for c, r in enumerate(rows)) for rows in itertools.permutations(range(n), m)
    )


@pytest.mark.parametrize(("n", "m"), [(1, 1), (2, 3), (3, 3), (4, 2), (5, 5), (6, 4), (3, 7)])
def test_assignment_matches_brute_force(n, m):
    rng = np.random.default_rng(n * 10 + m)
    for _ in range(20):
        w = rng.random((n, m)) * (rng.random((n, m)) < 0.7)
        pairs = max_weight_assignment(w)
        assert len(pairs) == min(n, m)
        assert len({r for r, _ in pairs}) == len({c for _, c in pairs}) == len(pairs)
        assert sum(w[r, c] for r, c in pairs) == pytest.approx(brute_force_best(w))


def test_assignment_edge_cases():
    assert max_weight_assignment(np.zeros((0, 3))) == []
    assert max_weight_assignment(np.zeros((3, 0))) == []
    assert max_weight_assignment(np.array([[0.2, 0.9]])) == [(0, 1)]
    with pytest.raises(ValueError, match="2-D"):
        max_weight_assignment(np.zeros(3))


def test_input_errors_name_the_problem():
    truth = block_truth()
    with pytest.raises(ValueError, match=r"prediction 0 has a mask of shape \(4, 4\)"):
        match_instances([Prediction(1, np.ones((4, 4), bool))], truth)
    with pytest.raises(ValueError, match="prediction 0 has class id 0"):
        match_instances([Prediction(0, truth.mask(1))], truth)
    unlabelled = truth_of(np.ones((2, 2), np.int32), {})
    with pytest.raises(ValueError, match="instance 1 is in the instance map but has no class"):
        match_instances([], unlabelled)


def test_accumulator_over_frames():
    acc = MetricAccumulator()
    assert acc.count == 0 and math.isnan(acc.mean_iou) and math.isnan(acc.false_rate(0.5))
    acc.add(FrameScore(ious={1: 0.9, 2: 0.6}, false_positives=1))
    acc.add(FrameScore(ious={1: 0.7, 3: 0.0}, false_positives=0))
    acc.add(FrameScore(ious={}, false_positives=2))  # a frame with nothing to score
    assert acc.count == 4 and acc.frames == 3
    assert acc.mean_iou == pytest.approx(2.2 / 4)
    assert acc.false_rate(0.5) == pytest.approx(1 / 4)
    assert acc.false_rate(0.75) == pytest.approx(3 / 4)
    assert acc.summary() == {
        "frames": 3,
        "objects": 4,
        "mean_iou": pytest.approx(0.55),
        "false_rate_50": 0.25,
        "false_rate_75": 0.75,
        "false_positives": 3,
    }
    other = MetricAccumulator()
    other.add(FrameScore(ious={5: 1.0}, false_positives=0))
    acc.merge(other)
    assert acc.count == 5 and acc.frames == 4 and acc.mean_iou == pytest.approx(3.2 / 5)
    np.testing.assert_allclose(acc.ious, [0.9, 0.6, 0.7, 0.0, 1.0])


def test_perfect_predictions_on_a_synthetic_frame():
    from edgeis.datasets.synthetic import SyntheticSource

    source = SyntheticSource("medium", seed=0, frames=10)
    truth = source.frame(5).truth
    ids = truth.visible_ids()
    predictions = [Prediction(truth.classes[k], truth.mask(k)) for k in ids]
    score = match_instances(predictions, truth)
    assert score.false_positives == 0
    assert all(v == 1.0 for v in score.ious.values())
    assert set(score.ious) | set(score.ignored) == set(ids)


def test_running_metrics_match_the_accumulator():
    from edgeis.scoring import FrameScore, MetricAccumulator, RunningMetrics

    rng = np.random.default_rng(5)
    full, running = MetricAccumulator(), RunningMetrics()
    for _ in range(50):
        ious = {i: float(v) for i, v in enumerate(rng.random(rng.integers(0, 6)), start=1)}
        score = FrameScore(ious=ious, false_positives=int(rng.integers(0, 2)))
        full.add(score)
        running.add(score)
    assert running.count == full.count and running.frames == full.frames
    assert running.mean_iou == pytest.approx(full.mean_iou)
    for threshold in (0.5, 0.75):
        assert running.false_rate(threshold) == full.false_rate(threshold)
    with pytest.raises(ValueError, match="not tracked"):
        running.false_rate(0.3)
