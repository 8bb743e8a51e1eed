"""The keyframe policy on the ``edgeis`` VO tracker's signals: it fires on new content and on
object motion, and stays quiet on a static view (issue 5, item 7)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from edgeis.client.interfaces import TrackedMask
from edgeis.client.keyframes import KeyframeConfig, KeyframePolicy, frame_signals
from edgeis.client.transfer.tracker import VoMaskTracker
from edgeis.datasets import open_source

H, W = 240, 320
# The rules the tracker's signals drive, alone: the time-driven ones (periodic refresh, a
# static object's mask age, any mask's age) off.
NO_REFRESH = KeyframeConfig(refresh_s=0.0, static_refresh_s=0.0, max_age_s=0.0)


@pytest.fixture(scope="module")
def panorama() -> np.ndarray:
    """(240, 960, 3): three synthetic views side by side, half size."""
    views = [open_source(f"synthetic:medium:seed={s}").frame(0).image for s in (3, 4, 5)]
    return np.concatenate([v[::2, ::2] for v in views], axis=1)


def intrinsics():
    from edgeis.camera import CameraIntrinsics

    return CameraIntrinsics(fx=280.0, fy=280.0, cx=W / 2, cy=H / 2, width=W, height=H)


def edge_mask(instance_id: int, mask: np.ndarray) -> TrackedMask:
    return TrackedMask(
        instance_id=instance_id, class_id=1, score=1.0, mask=mask, source_frame=0, method="edge"
    )


def run(frames, masks, policy: KeyframePolicy) -> list[tuple[int, str]]:
    """Feed frames to a VO tracker whose edge result for frame 0 is ``masks``; the rules that
    fired, by frame (nothing is sent, so the edge result stays that of frame 0)."""
    tracker = VoMaskTracker(intrinsics())
    fired = []
    edge = {m.instance_id: m.mask for m in masks}
    for index, image in enumerate(frames):
        shown = tracker.predict(index, image)
        if index == 0:
            tracker.update(0, image, masks)
            continue
        signals = frame_signals(tracker, shown, edge, edge_result_seen=True)
        rule = policy.rule(index, signals)
        if rule is not None:
            fired.append((index, rule))
    return fired


def with_patch(background: np.ndarray, patch: np.ndarray, x: int, y: int):
    image = background.copy()
    image[y : y + patch.shape[0], x : x + patch.shape[1]] = patch
    mask = np.zeros(background.shape[:2], bool)
    mask[y : y + patch.shape[0], x : x + patch.shape[1]] = True
    return image, mask


def test_static_view_stays_quiet(panorama):
    background, patch = panorama[:, :W], panorama[60:140, 700:780]
    image, mask = with_patch(background, patch, 100, 80)
    assert run([image] * 25, [edge_mask(1, mask)], KeyframePolicy(NO_REFRESH, fps=30)) == []


def test_fires_on_new_content_as_the_view_pans(panorama):
    step = 8  # px per frame to the right
    frames = [panorama[:, i * step : i * step + W].copy() for i in range(45)]
    fired = run(frames, [], KeyframePolicy(NO_REFRESH, fps=30))
    assert fired, "the pan never triggered a send"
    first, rule = fired[0]
    assert rule == "new-content"
    assert 0.15 * W <= first * step <= 0.6 * W  # about t = 25 % of the view is new by then


def test_fires_on_object_motion(panorama):
    background, patch = panorama[:, :W], panorama[60:140, 700:780]
    frames, masks = [], []
    for i in range(20):
        image, mask = with_patch(background, patch, 60 + 4 * i, 80)  # 4 px per frame
        frames.append(image)
        masks.append(mask)
    quarter = dataclasses.replace(NO_REFRESH, pose_change=0.25)
    fired = run(frames, [edge_mask(1, masks[0])], KeyframePolicy(quarter, fps=30))
    assert fired, "the moving object never triggered a send"
    first, rule = fired[0]
    assert rule == "object-motion"
    assert first <= 10  # 0.25 of an 80 px object is 20 px: 5 frames, with some slack


def test_a_mask_carried_unrefreshed_asks_for_a_frame_at_its_age_limit(panorama):
    background, patch = panorama[:, :W], panorama[60:140, 700:780]
    image, mask = with_patch(background, patch, 100, 80)
    aged = KeyframePolicy(KeyframeConfig(refresh_s=0.0), fps=30)
    first, rule = run([image] * 25, [edge_mask(1, mask)], aged)[0]
    assert rule in ("static-drift", "mask-age") and first <= 12  # 0.4 s at 30 fps
