"""When the device sends a frame to the edge (paper V): the offload policies and their signals.

Two policies, by name (``POLICIES``, ``build_policy``), neither ever with more than
``max_in_flight`` requests out:

``best-effort`` (``BestEffortPolicy``) sends the newest frame whenever a request slot is free.

``keyframe`` (``KeyframePolicy``) sends a frame when any rule fires:

* ``initial``: the device has no edge result yet;
* ``new-content``: the share of the frame's features on content no edge result labelled
  (features first seen after the last edge frame) exceeds ``new_content_share`` (t = 0.25);
* ``static-drift``: an object the tracker carries through 3D as static shows a mask at least
  ``static_refresh_s`` old. Its world pose does not change, so no motion rule fires for it,
  but its projection drifts as the camera moves on from the edge frame (depth error, the
  parts the edge frame did not see), faster with age than a mask carried by flow drifts;
* ``object-motion``: a tracked object moved by more than ``pose_change`` since its last edge
  mask. Objects the tracker carries through 3D as static keep their world pose (change 0);
  for the others the change is measured in the image, as ``mask_motion`` of the edge mask and
  the predicted mask: centroid shift over the object's size plus the log area ratio (which
  the camera's own motion moves too, so the threshold is a large share of the object);
* ``low-confidence``: an object's transfer confidence (0..1) fell below ``min_confidence``;
* ``mask-age``: a shown mask is at least ``max_age_s`` old (any object, carried any way);
* ``refresh``: ``refresh_s`` seconds since the last frame sent (periodic refresh).

The signals come from the tracker's ``signals()`` (``TrackerSignals``; the ``edgeis`` VO
tracker reports them) and the masks it shows (``frame_signals``). A tracker that reports None
offers no new-content share, no confidence and no static objects: then only ``initial``,
``object-motion`` (from the masks it shows) and ``refresh`` can fire. Every object is taken as
dynamic unless the tracker says it is static. The region partition of a sent frame reads the
same signals (``edgeis.client.pipeline``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from edgeis.client.interfaces import MaskTracker, TrackedMask
from edgeis.client.slots import RequestSlots
from edgeis.configspec import check_settings, setting

POLICIES: tuple[str, ...] = ("best-effort", "keyframe")

MOTION_MIN_SIZE_PX = 32

METHOD_CONFIDENCE: dict[str, float] = {
    "edge": 1.0,
    "vo": 1.0,
    "vo-object": 0.8,  # a moving object carried by its own rigid fit, as sure as a homography
    "homography": 0.8,
    "flow": 0.6,
    "shift": 0.3,
    "hold": 0.1,
}
"""Transfer confidence by the method that carried a mask, for trackers that report signals but
no confidence of their own for an object."""


@dataclass(frozen=True, kw_only=True)
class KeyframeConfig:
    """Knobs of the keyframe policy (the ``[keyframe]`` table of the client config)."""

    new_content_share: float = setting(
        0.25, min=0, max=1,
        help="t, the share of features on unlabelled content that triggers a send",
    )  # fmt: skip
    static_refresh_s: float = setting(
        0.2, min=0,
        help="age of a static 3D-carried object's mask that triggers a send (0 turns the rule "
        "off)",
    )  # fmt: skip
    pose_change: float = setting(
        1.0, min=0,
        help="image motion of an object since its edge mask (share of its size) that triggers "
        "a send",
    )  # fmt: skip
    min_confidence: float = setting(
        0.3, min=0, max=1,
        help="transfer confidence below which a send is triggered (0 turns the rule off)",
    )  # fmt: skip
    max_age_s: float = setting(
        0.4, min=0, help="age of any shown mask that triggers a send (0 turns the rule off)"
    )
    refresh_s: float = setting(2.0, min=0, help="periodic refresh (0 turns it off)")

    def __post_init__(self) -> None:
        check_settings(self)


def _no_points() -> np.ndarray:
    return np.zeros((0, 2), np.float32)


@dataclass(frozen=True, kw_only=True)
class ObjectSignal:
    """One shown object: pose_change (share of its size, see ``mask_motion``), confidence 0..1,
    dynamic (moves in the world, or not known to be static), source_frame (the frame of the edge
    result its mask derives from; None: not known, and no age rule fires for it)."""

    instance_id: int
    pose_change: float
    confidence: float
    dynamic: bool
    source_frame: int | None = None


@dataclass(frozen=True, kw_only=True)
class KeyframeSignals:
    """Everything the policy and the region partition need about one frame."""

    has_edge_result: bool
    new_content_share: float = 0.0
    new_content_xy: np.ndarray = field(default_factory=_no_points)
    objects: tuple[ObjectSignal, ...] = ()

    def is_static(self, instance_id: int) -> bool:
        """Whether the object is known to be static."""
        return any(o.instance_id == instance_id and not o.dynamic for o in self.objects)


def mask_motion(reference: np.ndarray, current: np.ndarray) -> float:
    """How far the (H, W) bool ``current`` mask moved from ``reference``: centroid shift divided
    by the object's size (sqrt of its reference area, at least MOTION_MIN_SIZE_PX, so a few
    pixels' jitter of a tiny object does not count as large motion), plus |log(area ratio)|;
    inf when either mask is empty."""
    area_ref, area_now = int(reference.sum()), int(current.sum())
    if area_ref == 0 or area_now == 0:
        return math.inf
    ys0, xs0 = np.nonzero(reference)
    ys1, xs1 = np.nonzero(current)
    shift = math.hypot(xs1.mean() - xs0.mean(), ys1.mean() - ys0.mean())
    size = math.sqrt(max(area_ref, MOTION_MIN_SIZE_PX**2))
    return shift / size + abs(math.log(area_now / area_ref))


def frame_signals(
    tracker: MaskTracker,
    shown: Sequence[TrackedMask],
    edge_masks: Mapping[int, np.ndarray],
    *,
    edge_result_seen: bool,
) -> KeyframeSignals:
    """Signals of the frame just predicted: ``shown`` are its masks, ``edge_masks`` the (H, W)
    bool masks of the last edge result by instance id, ``edge_result_seen`` whether one came."""
    reported = tracker.signals()
    objects = []
    for m in shown:
        static = reported is not None and m.instance_id in reported.static_ids
        reference = edge_masks.get(m.instance_id)
        change = 0.0 if static or reference is None else mask_motion(reference, m.mask)
        if reported is None:
            confidence = 1.0
        else:
            confidence = reported.confidence.get(
                m.instance_id, METHOD_CONFIDENCE.get(m.method, 1.0)
            )
        objects.append(
            ObjectSignal(
                instance_id=m.instance_id,
                pose_change=change,
                confidence=confidence,
                dynamic=not static,
                source_frame=m.source_frame,
            )
        )
    if reported is None:
        return KeyframeSignals(has_edge_result=edge_result_seen, objects=tuple(objects))
    return KeyframeSignals(
        has_edge_result=edge_result_seen and reported.has_edge_result,
        new_content_share=reported.new_content_share,
        new_content_xy=reported.new_content_xy,
        objects=tuple(objects),
    )


def _age(frame_index: int, obj: ObjectSignal) -> float:
    """Frames since the edge frame of ``obj``'s mask (-inf when not known)."""
    return -math.inf if obj.source_frame is None else frame_index - obj.source_frame


class KeyframePolicy(RequestSlots):
    """Sends a frame when a rule of the module docstring fires and a request slot is free.

    ``reason`` names the rule that fired on the last ``should_send`` that said yes.
    """

    name = "keyframe"

    def __init__(self, config: KeyframeConfig, *, fps: float, max_in_flight: int = 1) -> None:
        super().__init__(max_in_flight)
        if fps <= 0:
            raise ValueError(f"fps must be > 0, got {fps}")
        self.config = config
        self.reason: str | None = None
        self._refresh_frames = config.refresh_s * fps
        self._static_frames = config.static_refresh_s * fps
        self._max_age_frames = config.max_age_s * fps
        self._last_sent: int | None = None

    def rule(self, frame_index: int, signals: KeyframeSignals | None) -> str | None:
        """The first rule that fires for this frame (ignoring the in-flight limit), or None."""
        c = self.config
        if signals is None or not signals.has_edge_result:
            return "initial"
        if signals.new_content_share > c.new_content_share:
            return "new-content"
        if self._static_frames > 0 and any(
            not o.dynamic and _age(frame_index, o) >= self._static_frames for o in signals.objects
        ):
            return "static-drift"
        if any(o.pose_change > c.pose_change for o in signals.objects):
            return "object-motion"
        if any(o.confidence < c.min_confidence for o in signals.objects):
            return "low-confidence"
        if self._max_age_frames > 0 and any(
            _age(frame_index, o) >= self._max_age_frames for o in signals.objects
        ):
            return "mask-age"
        if self._refresh_frames > 0 and (
            self._last_sent is None or frame_index - self._last_sent >= self._refresh_frames
        ):
            return "refresh"
        return None

    def should_send(self, frame_index: int, signals: KeyframeSignals | None = None) -> bool:
        """Whether to offload frame ``frame_index`` now; the caller then calls ``sent``."""
        if not self.slot_free:
            return False
        self.reason = self.rule(frame_index, signals)
        if self.reason is None:
            return False
        self._last_sent = frame_index
        return True


class OffloadPolicy(Protocol):
    """Decides per frame; ``sent`` and ``finished`` keep its count of requests in flight."""

    name: str
    in_flight: int

    def should_send(self, frame_index: int, signals: KeyframeSignals | None = None) -> bool: ...

    def sent(self) -> None: ...

    def finished(self) -> None: ...


class BestEffortPolicy(RequestSlots):
    """Send the newest frame whenever fewer than ``max_in_flight`` requests are outstanding."""

    name = "best-effort"
    reason = "best-effort"

    def __init__(self, max_in_flight: int = 1) -> None:
        super().__init__(max_in_flight)

    def should_send(self, frame_index: int, signals: KeyframeSignals | None = None) -> bool:
        """Whether to offload frame ``frame_index`` now (``signals`` are ignored)."""
        return self.slot_free


def build_policy(
    name: str, *, max_in_flight: int, fps: float, keyframe: KeyframeConfig | None = None
) -> OffloadPolicy:
    """The policy called ``name`` (one of POLICIES)."""
    if name == "best-effort":
        return BestEffortPolicy(max_in_flight=max_in_flight)
    if name == "keyframe":
        return KeyframePolicy(keyframe or KeyframeConfig(), fps=fps, max_in_flight=max_in_flight)
    raise ValueError(f"unknown policy {name!r}; known: {POLICIES}")
