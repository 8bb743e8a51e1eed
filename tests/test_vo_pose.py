"""The VO keeps its pose: a fast synthetic walk written as a KITTI sequence (the homography
start), a map that loses its points (the bridge), a covered lens (relocalisation) and the
shared KITTI clip at half its frame rate."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from edgeis.client.vo.features import lk_image, track_lk
from edgeis.client.vo.odometry import VisualOdometry
from edgeis.client.vo.pinhole import PinholeCamera
from edgeis.client.vo.pose import centre
from edgeis.datasets import KittiSource, SyntheticSource
from edgeis.datasets.kitti_export import write_kitti
from edgeis.evaluation.pose_eval import align_similarity, evaluate_poses


def test_vo_poses_a_fast_synthetic_walk_at_kitti_rate(tmp_path: Path) -> None:
    """The fast walk at 10 fps starts with a turn that one plane of the room explains (the
    homography start) and runs past objects close to the camera."""
    write_kitti(SyntheticSource("hard", seed=0, motion="fast", frames=90), tmp_path, step=3)
    source = KittiSource(tmp_path)
    result = evaluate_poses(source, source.intrinsics)
    assert result.posed >= 0.95 * result.frames
    assert result.ate_percent <= 2.0


def _trajectory_error(poses: dict[int, np.ndarray], source: SyntheticSource) -> float:
    """RMS camera-centre error of world -> camera ``poses`` (frame -> T_cw) after similarity
    alignment, over the length of the true path through them."""
    posed = sorted(poses)
    est = np.array([centre(poses[i]) for i in posed])
    true = np.array([centre(source.T_cw(i)) for i in posed])
    s, R, t = align_similarity(est, true)
    error = np.linalg.norm(s * est @ R.T + t - true, axis=1)
    return float(np.sqrt(np.mean(error**2)) / np.linalg.norm(np.diff(true, axis=0), axis=1).sum())


def test_a_map_that_loses_its_points_keeps_its_pose_and_scale() -> None:
    """Every map point dropped twice: the VO poses the next frames from the tracks it shares
    with the last posed frame, at the map's scale, without starting a new map."""
    source = SyntheticSource("medium", seed=0, motion="medium", frames=60)
    vo = VisualOdometry(PinholeCamera(source.intrinsics))
    for index in range(0, 60, 2):
        vo.process(index, cv2.cvtColor(source.frame(index).image, cv2.COLOR_BGR2GRAY))
        if index in (24, 40):
            vo.map.reset_points()
    assert vo.epoch == 0 and vo.initialised
    poses = {i: f.T_cw for i, f in vo.frames.items() if f.T_cw is not None}
    assert len(poses) >= 28
    assert _trajectory_error(poses, source) < 0.02


def test_a_covered_lens_does_not_lose_the_map() -> None:
    """Two black frames break every track: the next frame finds the map's points again from
    the last posed frame (relocalisation), so the map and its scale are kept."""
    source = SyntheticSource("medium", seed=0, motion="medium", frames=60)
    vo = VisualOdometry(PinholeCamera(source.intrinsics))
    for index in range(0, 60, 2):
        gray = cv2.cvtColor(source.frame(index).image, cv2.COLOR_BGR2GRAY)
        vo.process(index, np.zeros_like(gray) if index in (30, 32) else gray)
        if index == 34:
            assert vo.frames[index].T_cw is not None
    assert vo.epoch == 0
    poses = {i: f.T_cw for i, f in vo.frames.items() if f.T_cw is not None}
    assert len(poses) >= 28 and 30 not in poses
    assert _trajectory_error(poses, source) < 0.02


def test_the_shared_kitti_clip_at_half_rate_keeps_its_pose(
    shared_data: Path, tmp_path: Path
) -> None:
    """Every second frame of the KITTI clip (5 fps: about 2.4 m between frames): every frame
    is posed in one map."""
    write_kitti(KittiSource(shared_data / "kitti_odometry" / "seq_a"), tmp_path, step=2)
    source = KittiSource(tmp_path)
    result = evaluate_poses(source, source.intrinsics)
    assert result.posed == result.frames == 26


def test_lk_from_a_predicted_motion_follows_a_shift_beyond_the_pyramid() -> None:
    """A 60 px shift is beyond what the pyramid finds from the point itself; started at the
    predicted position (and checked back from the point) LK follows it. A NaN guess is none."""
    rng = np.random.default_rng(3)
    texture = cv2.GaussianBlur(rng.uniform(0, 255, (240, 400)).astype(np.float32), (0, 0), 2.0)
    texture = cv2.normalize(texture, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    prev, cur = texture[:, :320].copy(), texture[:, 60:380].copy()  # content moves 60 px left
    xy = np.stack(np.meshgrid(np.arange(120, 300, 20), np.arange(40, 200, 20)), -1)
    xy = xy.reshape(-1, 2).astype(np.float32)
    shift = np.float32([-60, 0])
    _, ok = track_lk(lk_image(prev), lk_image(cur), xy)
    assert ok.mean() < 0.2
    moved, ok = track_lk(lk_image(prev), lk_image(cur), xy, xy + shift)
    assert ok.mean() > 0.9
    np.testing.assert_allclose(moved[ok], xy[ok] + shift, atol=0.2)
    unknown = np.full_like(xy, np.nan)
    _, ok_none = track_lk(lk_image(prev), lk_image(cur), xy, unknown)
    assert ok_none.mean() < 0.2
