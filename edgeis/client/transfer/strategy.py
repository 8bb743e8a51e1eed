"""What the transfer strategies share: one object as the current frame sees it (``ObjectView``),
the mask a strategy carried (``Carried``), and the two-step contract each strategy keeps.

A strategy first ``fit``s the object's motion to the current frame (the "objects" stage: its
pose, a homography, where dense flow should run) and returns None when it cannot carry the
object; then it ``draw``s the mask that motion gives (the "masks" stage), or None to hand the
object on to the next strategy. ``VoMaskTracker`` tries them in order and times both steps
through a ``StageObserver``; no strategy times itself.
"""

from __future__ import annotations

import math
from contextlib import AbstractContextManager
from dataclasses import dataclass
from typing import Protocol, TypeVar

import numpy as np

from edgeis.client.interfaces import TrackedMask, TransferMethod
from edgeis.client.transfer.appearance import ColourModel
from edgeis.client.vo.frame import VoFrame

# This share of an object's inner tracks fitting one rigid motion within RIGID_PX: it moves
# rigidly (looser, and the bodies of deforming animals pass while their legs do not follow).
# Both the object's own PnP (``rigid``) and the close homography (``homography``) use it.
RIGID_INLIER_SHARE = 0.9
RIGID_PX = 1.0


@dataclass(frozen=True)
class ObjectSupport:
    """Support of one object's transfer: points (the in-mask points with depth for a 3D
    transfer, the in-mask tracks for a 2D one), the method used, and for a 3D transfer the
    reprojection error (px) of its points under the motion used (nan: none)."""

    points: int
    method: TransferMethod
    reprojection_px: float = math.nan


@dataclass
class ShownMask:
    """The mask an object was shown with: frame index and (H, W) bool mask, or float32 soft mask
    (>= 0.5 is inside) where flow produced it; the flow path carries it on from there."""

    frame: int
    soft: np.ndarray


@dataclass(frozen=True, kw_only=True)
class Carried:
    """One object's mask on the current frame: (H, W) bool ``mask``, the ``method`` that carried
    it, its ``depth`` (for the occlusion order; inf: unknown, drawn without cutting others),
    its ``support``, and the (H, W) float32 ``soft`` mask where dense flow produced it (carried
    on by flow from there)."""

    mask: np.ndarray
    method: TransferMethod
    support: ObjectSupport
    depth: float = math.inf
    soft: np.ndarray | None = None


@dataclass(frozen=True, kw_only=True)
class ObjectView:
    """One source object as the current frame sees it.

    obj: the source (edge) mask; source, frame: the VO frames of the edge result and the
    current one (different frames); image: the current (H, W, 3) uint8 BGR or (H, W) grey
    image; src_i, dst_i: indices into source's and frame's features of the tracks both share
    that start inside the mask; fit_src_xy, fit_dst_xy: (M, 2) pixels of those the 2D fits use
    (the ones well inside the mask when there are enough: tracks at the contour may follow the
    background or the occluding edge); core: the mask's (H, W) uint8 core (``core_mask``);
    shown: what the object was last shown with (None: not yet); colour: its colour model (None:
    none learnt).
    """

    obj: TrackedMask
    source: VoFrame
    frame: VoFrame
    image: np.ndarray
    src_i: np.ndarray
    dst_i: np.ndarray
    fit_src_xy: np.ndarray
    fit_dst_xy: np.ndarray
    core: np.ndarray
    shown: ShownMask | None
    colour: ColourModel | None


Motion = TypeVar("Motion")


class Strategy(Protocol[Motion]):
    """One way of carrying an object's mask (see the module docstring)."""

    def fit(self, view: ObjectView) -> Motion | None:
        """The object's motion to ``view.frame``, or None when this strategy cannot carry it."""
        ...

    def draw(self, view: ObjectView, motion: Motion) -> Carried | None:
        """The mask ``motion`` gives on ``view.frame``, or None to hand the object on."""
        ...


class StageObserver(Protocol):
    """Times named stages of a frame (``edgeis.client.vo.timing.StageClock`` is one)."""

    def stage(self, name: str) -> AbstractContextManager[None]:
        """A context that times its ``with`` block under ``name``."""
        ...
