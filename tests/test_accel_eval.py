"""How ``edgeis accel-eval`` counts the objects that come into view and are found."""

from __future__ import annotations

import numpy as np

from edgeis.datasets import GroundTruth
from edgeis.evaluation.accel_eval import Appearances
from edgeis.scoring import Prediction

H, W = 60, 80


def _truth(*boxes: tuple[int, int, int, int]) -> GroundTruth:
    """Instance k + 1 fills boxes[k] (x0, y0, x1, y1); class 1 for all."""
    imap = np.zeros((H, W), np.int32)
    for k, (x0, y0, x1, y1) in enumerate(boxes):
        imap[y0:y1, x0:x1] = k + 1
    return GroundTruth(instance_map=imap, classes={k + 1: 1 for k in range(len(boxes))})


def _found(*boxes: tuple[int, int, int, int]) -> list[Prediction]:
    out = []
    for x0, y0, x1, y1 in boxes:
        mask = np.zeros((H, W), bool)
        mask[y0:y1, x0:x1] = True
        out.append(Prediction(1, mask))
    return out


A, B = (0, 0, 20, 20), (40, 20, 70, 50)


def test_an_object_found_by_its_second_result_counts_and_one_missed_twice_does_not():
    seen = Appearances()
    seen.frame(_truth(A), counting=False)  # in view before the first result: not counted
    seen.frame(_truth(A, B), counting=True)
    assert seen.appeared == 1
    seen.result(_truth(A, B), _found(A))
    seen.result(_truth(A, B), _found(A, B))
    assert seen.found == 1

    missed = Appearances()
    missed.frame(_truth(A, B), counting=True)
    missed.result(_truth(A, B), _found(A))
    missed.result(_truth(A, B), _found(A))
    missed.result(_truth(A, B), _found(A, B))  # a third result is too late
    assert (missed.appeared, missed.found) == (2, 1)


def test_a_result_on_a_frame_where_the_object_is_out_of_view_costs_it_no_chance():
    seen = Appearances()
    seen.frame(_truth(B), counting=True)
    seen.result(_truth(A), _found(A))
    seen.result(_truth(A), _found(A))
    seen.result(_truth(B), _found(B))
    assert (seen.appeared, seen.found) == (1, 1)
