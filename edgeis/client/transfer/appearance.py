"""Per-object colour model from the edge result, refining a flow-carried mask near its contour.

Dense flow is least reliable at an object's boundary (the flow of the background and of the
object meet there and are smoothed together), and a mask chained through it drifts there frame
by frame. The edge result says which colours are the object's and which are those of the
background around it; on a later frame, within BAND_PX of the carried contour, each pixel is
decided by the two together, in log-odds: the signed distance to the carried contour (px; the
shape prior, confident far from the contour) plus the log ratio of the pixel's colour under the
object's and the nearby background's histograms (at most about 7, so colour moves the contour by
a few pixels where it is decisive and not at all where the two histograms agree). Where the
flow's forward-backward check fails (occlusion, a part moving faster than the flow follows) the
shape prior is weakened in proportion, so colour decides more there. This is the
colour-and-shape combination of classical video cut-out (Bai et al., Video SnapCut, 2009) with
one model per object instead of per contour window, which scored as well on DAVIS at a fraction
of the cost. The decided mask is last filtered edge-aware by the frame's intensities
(``edge_aware``, a guided filter), which snaps its edge to the image's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

COLOUR_BINS = 16  # histogram bins per BGR channel (16^3 colours)
BAND_PX = 30  # colour decides within this distance of the contour; the background sample too
# The colour probability is smoothed (isolated pixels) by a Gaussian of THIN_BLUR_SHARE of the
# mask's half-thickness (its largest distance inside), within MIN_ and COLOUR_BLUR_SIGMA_PX: a
# wider blur takes a part a few pixels thin for the background around it.
COLOUR_BLUR_SIGMA_PX = 3.0
MIN_COLOUR_BLUR_SIGMA_PX = 0.5
THIN_BLUR_SHARE = 0.05
PSEUDO_COUNT = 0.5  # added to every histogram bin: a colour never seen is no evidence
PROBABILITY_FLOOR = 1e-3  # colour log-odds are clipped at log(999) ~ 6.9
# Where the flow's forward-backward check disagrees by e px, the shape prior is divided by
# 1 + FB_WEIGHT * min(e, FB_MAX_PX): the flow is unreliable there (an occlusion, a fast part).
FB_WEIGHT = 0.5
FB_MAX_PX = 10.0
# The decided mask is then filtered by the grey image (``edge_aware``): a guided filter of
# radius sqrt(area) / GUIDE_SIZE_PER_RADIUS px, at most GUIDE_RADIUS_PX (none under 1 px; half
# of it, at least 1, on the half-resolution grid it is fitted on), regularisation GUIDE_EPS
# (intensities in [0, 1]), over the mask's box grown by GUIDE_BAND_PX.
GUIDE_RADIUS_PX = 4
GUIDE_SIZE_PER_RADIUS = 30.0
GUIDE_EPS = 1e-3
GUIDE_BAND_PX = 20


def colour_index(image: np.ndarray) -> np.ndarray:
    """(h, w) int32 histogram bin of each pixel of (h, w, 3) uint8 BGR ``image``."""
    q = (image // (256 // COLOUR_BINS)).astype(np.int32)
    return (q[..., 0] * COLOUR_BINS + q[..., 1]) * COLOUR_BINS + q[..., 2]


def signed_distance(mask: np.ndarray) -> np.ndarray:
    """(h, w) float32 distance (px) of each pixel of (h, w) bool ``mask`` to the other side of
    its contour: positive inside, negative outside."""
    inside = cv2.distanceTransform(mask.view(np.uint8), cv2.DIST_L2, 3)
    outside = cv2.distanceTransform((~mask).view(np.uint8), cv2.DIST_L2, 3)
    return inside - outside


def band_box(mask: np.ndarray, band: int) -> tuple[int, int, int, int] | None:
    """(x0, y0, x1, y1) end-exclusive box of (H, W) bool ``mask`` grown by ``band`` + 1 px and
    clipped to the image; None for an empty mask."""
    x, y, bw, bh = cv2.boundingRect(mask.view(np.uint8))
    if bw == 0:
        return None
    h, w = mask.shape
    grow = band + 1
    return max(0, x - grow), max(0, y - grow), min(w, x + bw + grow), min(h, y + bh + grow)


def edge_aware(gray: np.ndarray, soft: np.ndarray) -> np.ndarray:
    """(H, W) float32 soft mask: (H, W) soft (float32) or bool ``soft`` filtered by the guided
    filter (He et al., 2010) of grey (H, W) uint8 ``gray`` within GUIDE_BAND_PX of its box; the
    rest as it was. The filter is locally a linear function of the intensity, so the mask's
    edge moves onto the nearest intensity edge and follows it where the flow and the colours
    left it a pixel or two off (thin parts, blurred boundaries). Its radius grows with the
    object (GUIDE_SIZE_PER_RADIUS): where the intensities do not separate object and background
    the filter only blurs, and a window as wide as a small object's parts rounds them off. The
    linear coefficients are fitted at half resolution and applied at full (the fast guided
    filter, He and Sun, 2015): a quarter of the box filters' cost, the same masks."""
    out = np.asarray(soft, np.float32).copy()
    hard = out >= 0.5
    radius = min(GUIDE_RADIUS_PX, round(math.sqrt(int(hard.sum())) / GUIDE_SIZE_PER_RADIUS))
    box = band_box(hard, GUIDE_BAND_PX)
    if box is None or radius < 1:
        return out
    x0, y0, x1, y1 = box
    guide = gray[y0:y1, x0:x1].astype(np.float32) * (1.0 / 255.0)
    h, w = guide.shape
    half = (max(1, w // 2), max(1, h // 2))
    small_i = cv2.resize(guide, half, interpolation=cv2.INTER_AREA)
    small_p = cv2.resize(out[y0:y1, x0:x1], half, interpolation=cv2.INTER_AREA)
    size = (2 * max(1, radius // 2) + 1,) * 2

    def mean(x: np.ndarray) -> np.ndarray:
        return cv2.boxFilter(x, -1, size)

    mean_i, mean_p = mean(small_i), mean(small_p)
    variance = mean(small_i * small_i) - mean_i * mean_i
    a = (mean(small_i * small_p) - mean_i * mean_p) / (variance + GUIDE_EPS)
    b = mean_p - a * mean_i
    full_a = cv2.resize(mean(a), (w, h), interpolation=cv2.INTER_LINEAR)
    full_b = cv2.resize(mean(b), (w, h), interpolation=cv2.INTER_LINEAR)
    out[y0:y1, x0:x1] = full_a * guide + full_b
    return out


@dataclass(frozen=True)
class ColourModel:
    """One object's colours against those of the background around it, from an edge result.

    probability: (COLOUR_BINS ** 3,) float32 P(object | colour bin), from the object's pixels
    and the background pixels within BAND_PX of it, each histogram normalised (equal priors).
    """

    probability: np.ndarray

    @classmethod
    def learn(cls, image: np.ndarray, mask: np.ndarray) -> ColourModel | None:
        """The model of (H, W) bool ``mask`` on (H, W, 3) uint8 BGR ``image``; None when the
        mask or the background around it is empty."""
        box = band_box(mask, BAND_PX)
        if box is None:
            return None
        x0, y0, x1, y1 = box
        crop = mask[y0:y1, x0:x1]
        near = (~crop) & (signed_distance(crop) >= -BAND_PX)
        if not near.any():
            return None
        index = colour_index(image[y0:y1, x0:x1])
        size = COLOUR_BINS**3
        fg = np.bincount(index[crop], minlength=size) + PSEUDO_COUNT
        bg = np.bincount(index[near], minlength=size) + PSEUDO_COUNT
        fg, bg = fg / fg.sum(), bg / bg.sum()
        return cls(probability=(fg / (fg + bg)).astype(np.float32))

    def refine(
        self, image: np.ndarray, soft: np.ndarray, flow_error: np.ndarray | None = None
    ) -> np.ndarray:
        """(H, W) float32 0/1 mask: (H, W) soft (float32, >= 0.5 inside) or bool ``soft`` with
        its pixels within BAND_PX of the contour decided by shape and colour together (module
        docstring) on (H, W, 3) uint8 BGR ``image``; the rest as it was. ``flow_error``: (H, W)
        float32 forward-backward disagreement (px) of the flow that carried ``soft``."""
        hard = np.asarray(soft >= 0.5)
        out = hard.astype(np.float32)
        box = band_box(hard, BAND_PX)
        if box is None:
            return out
        x0, y0, x1, y1 = box
        crop = np.ascontiguousarray(hard[y0:y1, x0:x1])
        distance = signed_distance(crop)
        if flow_error is not None:
            error = np.minimum(flow_error[y0:y1, x0:x1], FB_MAX_PX)
            distance_prior = distance / (1.0 + FB_WEIGHT * error)
        else:
            distance_prior = distance
        p = self.probability[colour_index(image[y0:y1, x0:x1])]
        sigma = float(np.clip(float(distance.max()) * THIN_BLUR_SHARE, MIN_COLOUR_BLUR_SIGMA_PX,
                              COLOUR_BLUR_SIGMA_PX))  # fmt: skip
        p = np.clip(cv2.GaussianBlur(p, (0, 0), sigma), PROBABILITY_FLOOR,
                    1.0 - PROBABILITY_FLOOR)  # fmt: skip
        evidence = distance_prior + np.log(p / (1.0 - p))
        decided = np.where(np.abs(distance) <= BAND_PX, evidence > 0, crop)
        out[y0:y1, x0:x1] = decided
        return out
