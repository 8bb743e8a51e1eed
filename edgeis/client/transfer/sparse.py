"""The last resort of the 2D transfer: a homography (or a shift) of the object's own tracked
features with loose thresholds, else the mask held.

Used for an object no other strategy carried: the VO could not carry it through 3D, its tracks
fit no close homography, and no dense flow is at hand.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from edgeis.client.interfaces import TransferMethod
from edgeis.client.transfer.homography import fit_homography, warp_mask
from edgeis.client.transfer.strategy import Carried, ObjectSupport, ObjectView


@dataclass(frozen=True)
class PlaneMotion:
    """A 2D motion of an object's tracks: H, the (3, 3) pixel transform (None: the mask is
    held), and the method it stands for."""

    H: np.ndarray | None
    method: TransferMethod


def fit_2d(src_xy: np.ndarray, dst_xy: np.ndarray) -> PlaneMotion:
    """The motion of matched (N, 2) feature pixels: "homography" with >= 8 matches of which 60 %
    fit one model, "shift" (median translation) with at least one match, else "hold"."""
    H = fit_homography(src_xy, dst_xy)
    if H is not None:
        return PlaneMotion(H, TransferMethod.HOMOGRAPHY)
    if len(src_xy):
        dx, dy = np.median(dst_xy - src_xy, axis=0)
        shift = np.array([[1.0, 0.0, dx], [0.0, 1.0, dy], [0.0, 0.0, 1.0]])
        return PlaneMotion(shift, TransferMethod.SHIFT)
    return PlaneMotion(None, TransferMethod.HOLD)


def transfer_2d(
    mask: np.ndarray, src_xy: np.ndarray, dst_xy: np.ndarray
) -> tuple[np.ndarray, TransferMethod]:
    """(H, W) bool ``mask`` carried by matched (N, 2) feature pixels (``fit_2d``), and the
    method used."""
    motion = fit_2d(src_xy, dst_xy)
    return (mask if motion.H is None else warp_mask(mask, motion.H)), motion.method


class SparseTransfer:
    """The fallback strategy: ``fit_2d`` on the object's tracks; it carries every object."""

    def fit(self, view: ObjectView) -> PlaneMotion:
        return fit_2d(view.fit_src_xy, view.fit_dst_xy)

    def draw(self, view: ObjectView, motion: PlaneMotion) -> Carried:
        mask = view.obj.mask if motion.H is None else warp_mask(view.obj.mask, motion.H)
        return Carried(
            mask=mask, method=motion.method,
            support=ObjectSupport(points=len(view.src_i), method=motion.method),
        )  # fmt: skip
