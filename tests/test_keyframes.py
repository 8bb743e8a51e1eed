"""The keyframe policy (paper V): its rules, its in-flight limit, and the signals it reads."""

from __future__ import annotations

import math

import numpy as np
import pytest

from edgeis.client.config import client_config_from_mapping
from edgeis.client.interfaces import TrackedMask, TrackerSignals
from edgeis.client.keyframes import (
    BestEffortPolicy,
    KeyframeConfig,
    KeyframePolicy,
    KeyframeSignals,
    ObjectSignal,
    build_policy,
    frame_signals,
    mask_motion,
)
from edgeis.client.trackers.hold import HoldLastMask

QUIET = KeyframeConfig(refresh_s=0.0)


def signals(share=0.0, change=0.0, confidence=1.0, edge=True) -> KeyframeSignals:
    obj = ObjectSignal(instance_id=1, pose_change=change, confidence=confidence, dynamic=True)
    return KeyframeSignals(has_edge_result=edge, new_content_share=share, objects=(obj,))


def test_each_rule_fires_on_its_own_signal():
    policy = KeyframePolicy(QUIET, fps=30.0)
    assert policy.rule(0, None) == "initial"
    assert policy.rule(0, signals(edge=False)) == "initial"
    assert policy.rule(0, signals()) is None
    assert policy.rule(0, signals(share=0.25)) is None  # t is exclusive: share must exceed it
    assert policy.rule(0, signals(share=0.26)) == "new-content"
    assert policy.rule(0, signals(change=0.9)) is None  # the camera's motion moves masks too
    assert policy.rule(0, signals(change=1.1)) == "object-motion"
    assert policy.rule(0, signals(confidence=0.2)) == "low-confidence"


def aged(source_frame, *, dynamic):
    obj = ObjectSignal(
        instance_id=1, pose_change=0.0, confidence=1.0, dynamic=dynamic, source_frame=source_frame
    )
    return KeyframeSignals(has_edge_result=True, objects=(obj,))


def test_a_static_object_carried_through_3d_is_refreshed_before_its_projection_drifts():
    policy = KeyframePolicy(KeyframeConfig(refresh_s=0.0, static_refresh_s=0.2), fps=30.0)
    assert policy.rule(105, aged(100, dynamic=False)) is None
    assert policy.rule(106, aged(100, dynamic=False)) == "static-drift"  # 6 frames: 0.2 s
    assert policy.rule(106, aged(100, dynamic=True)) is None  # a flow-carried mask waits
    assert policy.rule(106, aged(None, dynamic=False)) is None  # age unknown


def test_any_mask_is_refreshed_at_the_age_limit():
    policy = KeyframePolicy(KeyframeConfig(refresh_s=0.0, max_age_s=0.4), fps=30.0)
    assert policy.rule(111, aged(100, dynamic=True)) is None
    assert policy.rule(112, aged(100, dynamic=True)) == "mask-age"
    off = KeyframePolicy(KeyframeConfig(refresh_s=0.0, max_age_s=0.0), fps=30.0)
    assert off.rule(500, aged(100, dynamic=True)) is None


def test_periodic_refresh_counts_from_the_last_frame_sent():
    policy = KeyframePolicy(KeyframeConfig(refresh_s=1.0), fps=10.0)
    assert policy.should_send(0, signals()) and policy.reason == "refresh"  # nothing sent yet
    policy.sent()
    policy.finished()
    assert not any(policy.should_send(i, signals()) for i in range(1, 10))
    assert policy.should_send(10, signals()) and policy.reason == "refresh"


def test_never_more_than_max_in_flight():
    policy = KeyframePolicy(QUIET, fps=30.0, max_in_flight=2)
    busy = signals(share=0.9)
    assert policy.should_send(0, busy)
    policy.sent()
    assert policy.should_send(1, busy)
    policy.sent()
    assert not policy.should_send(2, busy)
    policy.finished()
    assert policy.should_send(3, busy)
    policy.sent()
    policy.finished()
    policy.finished()
    with pytest.raises(RuntimeError):
        policy.finished()


def test_static_view_stays_quiet():
    policy = KeyframePolicy(QUIET, fps=30.0)
    assert not any(policy.should_send(i, signals()) for i in range(300))


def test_policies_by_name():
    assert isinstance(build_policy("best-effort", max_in_flight=1, fps=30.0), BestEffortPolicy)
    assert build_policy("keyframe", max_in_flight=3, fps=30.0).max_in_flight == 3
    with pytest.raises(ValueError, match="unknown policy"):
        build_policy("sometimes", max_in_flight=1, fps=30.0)


def test_mask_motion_is_relative_to_the_object_size():
    a = np.zeros((100, 100), bool)
    a[10:50, 10:50] = True  # 40 x 40
    assert mask_motion(a, a) == 0.0
    assert mask_motion(a, np.roll(a, 20, axis=1)) == pytest.approx(0.5)
    assert mask_motion(a, np.roll(a, (12, 16), axis=(0, 1))) == pytest.approx(0.5)
    assert mask_motion(a, np.zeros_like(a)) == math.inf
    small = np.zeros((100, 100), bool)
    small[10:18, 10:18] = True  # 8 x 8: its size counts as 32 px
    assert mask_motion(small, np.roll(small, 8, axis=1)) == pytest.approx(0.25)


def tracked(mask, method="hold", instance_id=1):
    return TrackedMask(
        instance_id=instance_id, class_id=1, score=1.0, mask=mask, source_frame=0, method=method
    )


def test_frame_signals_without_tracker_signals_take_objects_as_dynamic_and_trusted():
    mask = np.zeros((100, 100), bool)
    mask[10:50, 10:50] = True
    shown = [tracked(np.roll(mask, 20, axis=0))]
    out = frame_signals(HoldLastMask(), shown, {1: mask}, edge_result_seen=True)
    assert out.has_edge_result and out.new_content_share == 0.0
    (obj,) = out.objects
    assert obj.dynamic and obj.confidence == 1.0 and obj.pose_change == pytest.approx(0.5)


def test_frame_signals_use_what_the_tracker_reports():
    class Reporting:
        name = "reporting"

        def signals(self):
            return TrackerSignals(
                has_edge_result=True,
                new_content_share=0.4,
                new_content_xy=np.array([[3.0, 4.0]], np.float32),
                static_ids=frozenset({1}),
                confidence={1: 0.9},
            )

    mask = np.zeros((50, 50), bool)
    mask[10:20, 10:20] = True
    shown = [tracked(np.roll(mask, 9, axis=1), "vo", 1), tracked(mask, "shift", 2)]
    out = frame_signals(Reporting(), shown, {1: mask, 2: mask}, edge_result_seen=True)
    static, moving = out.objects
    assert not static.dynamic and static.pose_change == 0.0 and static.confidence == 0.9
    assert static.source_frame == moving.source_frame == 0  # the masks' edge frame
    assert moving.dynamic and moving.confidence == 0.3  # rated by its method
    assert out.is_static(1) and not out.is_static(2)
    assert out.new_content_share == 0.4 and out.new_content_xy.shape == (1, 2)


def test_keyframe_and_encoding_knobs_load_from_config_tables():
    config = client_config_from_mapping(
        {
            "policy": "keyframe",
            "codec": "hevc-roi",
            "keyframe": {"new_content_share": 0.3, "refresh_s": 0.5},
            "encoding": {"tile_size": 64, "low": 20},
        }
    )
    assert config.keyframe.new_content_share == 0.3 and config.keyframe.refresh_s == 0.5
    assert config.encoding.tile_size == 64 and config.encoding.low == 20
    with pytest.raises(ValueError, match="refesh_s"):
        client_config_from_mapping({"keyframe": {"refesh_s": 1.0}})
    with pytest.raises(ValueError, match=r"codec must be one of .*, got 'gif'"):
        client_config_from_mapping({"codec": "gif"})
    with pytest.raises(ValueError, match="new_content_share"):
        KeyframeConfig(new_content_share=1.5)
    with pytest.raises(ValueError, match="max_age_s must be >= 0"):
        KeyframeConfig(max_age_s=-1.0)
