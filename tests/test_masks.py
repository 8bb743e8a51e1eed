"""Mask <-> contour ring conversions: exact round trips, holes, islands, limits."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from edgeis.masks import fit_rings, is_hole, mask_box, mask_to_rings, mask_to_wire, rings_to_mask
from edgeis.protocol import Instance
from edgeis.protocol.limits import MAX_RING_POINTS, MAX_RINGS


def test_hole_and_island_survive_the_round_trip():
    mask = np.zeros((50, 60), bool)
    mask[5:45, 5:55] = True
    mask[15:30, 20:40] = False  # hole
    mask[20:25, 25:30] = True  # island inside the hole
    rings = mask_to_rings(mask)
    assert sorted(is_hole(r) for r in rings) == [False, False, True]
    assert np.array_equal(rings_to_mask(rings, 50, 60), mask)


def test_single_pixels_and_lines_are_kept():
    mask = np.zeros((10, 10), bool)
    mask[2, 2] = True
    mask[5, 3:8] = True
    rings = mask_to_rings(mask)
    assert all(len(r) >= 3 and r.dtype == np.int32 for r in rings)
    assert np.array_equal(rings_to_mask(rings, 10, 10), mask)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), blur=st.floats(0.5, 4.0), level=st.floats(0.3, 0.7))
def test_random_blobs_round_trip_exactly(seed, blur, level):
    rng = np.random.default_rng(seed)
    mask = cv2.GaussianBlur(rng.random((40, 56)), (0, 0), blur) > level
    assert np.array_equal(rings_to_mask(mask_to_rings(mask), 40, 56), mask)


def test_simplification_stays_close():
    yy, xx = np.mgrid[:200, :200]
    disc = (xx - 100) ** 2 + (yy - 100) ** 2 < 80**2
    rings = mask_to_rings(disc, epsilon_px=1.0)
    assert sum(len(r) for r in rings) < 200
    back = rings_to_mask(rings, 200, 200)
    iou = (back & disc).sum() / (back | disc).sum()
    assert iou > 0.99


def test_fit_rings_caps_count_and_points():
    rng = np.random.default_rng(1)
    noisy = cv2.GaussianBlur(rng.random((300, 300)), (0, 0), 1.0) > 0.5
    rings = mask_to_rings(noisy)
    assert len(rings) > 10
    fitted = fit_rings(rings, max_rings=10, max_points=20)
    assert len(fitted) == 10 and all(len(r) <= 20 for r in fitted)
    areas = sorted((abs(cv2.contourArea(r)) for r in rings), reverse=True)
    kept = fit_rings(rings, max_rings=10, max_points=10**6)  # no simplification: the 10 largest
    assert [abs(cv2.contourArea(r)) for r in kept] == areas[:10]


def test_mask_box_is_exclusive_and_none_when_empty():
    mask = np.zeros((10, 10), bool)
    assert mask_box(mask) is None
    mask[2:5, 3:9] = True
    assert mask_box(mask) == (3.0, 2.0, 9.0, 5.0)


def test_mask_to_rings_leaves_the_callers_mask_as_it_was():
    mask = np.zeros((20, 20), np.uint8)
    mask[5:12, 4:9] = 255
    before = mask.copy()
    assert len(mask_to_rings(mask)) == 1
    assert np.array_equal(mask, before)


def test_fit_rings_never_thins_a_ring_below_three_points():
    line = np.zeros((60, 200), bool)
    for x in range(200):  # a one-pixel jagged line: its contour simplifies towards 2 points
        line[30 + (x % 2), x] = True
    rings = mask_to_rings(line)
    fitted = fit_rings(rings, max_rings=4, max_points=3)
    assert fitted and all(len(r) == 3 and r.dtype == np.int32 for r in fitted)
    with pytest.raises(ValueError, match="max_points"):
        fit_rings(rings, max_rings=4, max_points=2)


def test_mask_to_wire_fits_the_protocol_limits_and_is_none_when_empty():
    assert mask_to_wire(np.zeros((20, 20), bool), 1.0) is None
    rng = np.random.default_rng(2)
    speckle = cv2.GaussianBlur(rng.random((400, 400)), (0, 0), 0.8) > 0.5
    assert len(mask_to_rings(speckle)) > MAX_RINGS  # more than a reply may carry
    wire = mask_to_wire(speckle, 0.0)
    assert wire is not None
    box, rings = wire
    assert box == mask_box(speckle)
    assert len(rings) == MAX_RINGS and all(3 <= len(r) <= MAX_RING_POINTS for r in rings)
    Instance(class_id=1, score=0.9, box=box, rings=rings)  # the protocol accepts it as built
