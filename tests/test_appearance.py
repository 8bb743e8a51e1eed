"""The colour model refining a carried mask near its contour."""

from __future__ import annotations

import cv2
import numpy as np

from edgeis.client.transfer.appearance import BAND_PX, ColourModel
from edgeis.scoring import iou


def disk(centre: tuple[int, int], shape: tuple[int, int] = (200, 260)) -> np.ndarray:
    mask = np.zeros(shape, np.uint8)
    cv2.circle(mask, centre, 40, 1, -1)
    return mask.astype(bool)


def painted(mask: np.ndarray, seed: int) -> np.ndarray:
    """A reddish object on a greenish background, with noise (BGR uint8)."""
    rng = np.random.default_rng(seed)
    image = np.where(mask[..., None], (40, 40, 200), (60, 160, 50)).astype(np.int16)
    return np.clip(image + rng.integers(-20, 20, image.shape), 0, 255).astype(np.uint8)


def test_colour_pulls_a_drifted_contour_back_to_the_object() -> None:
    edge_mask = disk((120, 100))
    model = ColourModel.learn(painted(edge_mask, 0), edge_mask)
    assert model is not None
    truth = disk((130, 100))  # the object moved 10 px; the carried mask lags by 6 px
    carried = disk((124, 100)).astype(np.float32)
    image = painted(truth, 1)
    refined = model.refine(image, carried)
    assert refined.dtype == np.float32 and set(np.unique(refined)) <= {0.0, 1.0}
    before = iou(carried >= 0.5, truth)
    assert iou(refined >= 0.5, truth) > before + 0.04
    # The shape prior lets colour move the contour a few pixels a frame; chained over frames
    # (as the tracker does) the contour settles on the object.
    for _ in range(3):
        refined = model.refine(image, refined)
    assert iou(refined >= 0.5, truth) > 0.9 > before + 0.07


def test_without_colour_evidence_the_mask_stays() -> None:
    edge_mask = disk((120, 100))
    grey = np.full((*edge_mask.shape, 3), 128, np.uint8)  # object and background alike
    model = ColourModel.learn(grey, edge_mask)
    assert model is not None
    carried = disk((124, 100))
    assert np.array_equal(model.refine(grey, carried) >= 0.5, carried)


def test_pixels_far_from_the_contour_are_never_changed() -> None:
    edge_mask = disk((120, 100))
    model = ColourModel.learn(painted(edge_mask, 0), edge_mask)
    assert model is not None
    carried = disk((124, 100))
    everywhere = painted(np.ones_like(carried), 2)  # object colours all over the image
    refined = model.refine(everywhere, carried) >= 0.5
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * BAND_PX + 3,) * 2)
    core = cv2.erode(carried.astype(np.uint8), kernel) > 0
    far = cv2.dilate(carried.astype(np.uint8), kernel) == 0
    assert core.any() and refined[core].all() and not refined[far].any()
    assert refined.sum() > carried.sum() * 1.2  # the band did grow


def test_an_empty_mask_has_no_model() -> None:
    image = np.zeros((50, 60, 3), np.uint8)
    assert ColourModel.learn(image, np.zeros((50, 60), bool)) is None
    assert ColourModel.learn(image, np.ones((50, 60), bool)) is None
