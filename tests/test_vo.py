"""The VO on seeded synthetic scenes: pose accuracy, contour projection, the 2D fallback."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from edgeis.camera import CameraIntrinsics
from edgeis.client.interfaces import TrackedMask
from edgeis.client.transfer.mask_prediction import project_mask
from edgeis.client.transfer.sparse import transfer_2d
from edgeis.client.transfer.tracker import VoMaskTracker
from edgeis.client.vo.frame import VoFrame
from edgeis.client.vo.initializer import initialise, initialise_planar
from edgeis.client.vo.odometry import TrackingParams, VisualOdometry
from edgeis.client.vo.pinhole import PinholeCamera
from edgeis.client.vo.pose import solve_pose, to_matrix
from edgeis.datasets import SyntheticSource, open_source
from edgeis.evaluation.transfer_eval import edge_masks
from edgeis.scoring import iou

K_SMALL = CameraIntrinsics(fx=500.0, fy=500.0, cx=320.0, cy=240.0, width=640, height=480)


def angle_deg(R: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0))))


def pose_errors_deg(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """Rotation error and translation direction error (degrees) of a (4, 4) estimate (the
    translation is compared up to scale)."""
    t_est, t_true = T_est[:3, 3], T_true[:3, 3]
    cos = t_est @ t_true / (np.linalg.norm(t_est) * np.linalg.norm(t_true))
    direction = float(np.degrees(np.arccos(np.clip(cos, -1, 1))))
    return angle_deg(T_est[:3, :3].T @ T_true[:3, :3]), direction


def random_points(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.column_stack([rng.uniform(-2, 2, n), rng.uniform(-1.5, 1.5, n), rng.uniform(3, 8, n)])


def project(T: np.ndarray, xyz: np.ndarray) -> np.ndarray:
    pc = xyz @ T[:3, :3].T + T[:3, 3]
    return (pc @ K_SMALL.matrix.T)[:, :2] / pc[:, 2:3]


def test_pnp_with_outliers_recovers_the_pose() -> None:
    rng = np.random.default_rng(0)
    xyz = random_points(rng, 200)
    T = to_matrix(np.array([0.05, -0.1, 0.02]), np.array([0.3, -0.1, 0.2]))
    uv = project(T, xyz) + rng.normal(0, 0.5, (200, 2))
    uv[:40] += rng.uniform(-80, 80, (40, 2))  # 20 % gross outliers
    result = solve_pose(xyz, uv, K_SMALL.matrix)
    assert result is not None
    assert angle_deg(result.T_cw[:3, :3].T @ T[:3, :3]) < 0.2
    assert np.linalg.norm(result.T_cw[:3, 3] - T[:3, 3]) < 0.02
    assert result.inliers[40:].mean() > 0.95


def test_two_view_initialisation_up_to_scale() -> None:
    rng = np.random.default_rng(1)
    xyz = random_points(rng, 300)
    T1 = to_matrix(np.array([0.0, 0.05, 0.0]), np.array([-0.4, 0.0, 0.05]))
    result = initialise(K_SMALL.matrix, project(np.eye(4), xyz), project(T1, xyz))
    assert result is not None
    rotation_deg, direction_deg = pose_errors_deg(result.T_cw, T1)
    assert rotation_deg < 0.1 and direction_deg < 1.0
    good = np.isfinite(result.xyz[:, 0])
    scale = np.median(xyz[good, 2]) / np.median(result.xyz[good, 2])
    assert np.allclose(result.xyz[good] * scale, xyz[good], atol=0.05)


def relative_motion_errors(
    source: SyntheticSource, posed: dict[int, np.ndarray]
) -> tuple[float, float]:
    """Rotation error and translation direction error (degrees) of the estimated motion
    between the first and last of the ``posed`` frames (index -> T_cw)."""
    a, b = min(posed), max(posed)
    truth = source.T_cw(b) @ np.linalg.inv(source.T_cw(a))
    return pose_errors_deg(posed[b] @ np.linalg.inv(posed[a]), truth)


def floor_and_boxes(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(300, 3) points on a floor plane 1.5 below the camera, tilted away from it, and (120, 3)
    points of objects standing on it (off the plane)."""
    x, z = rng.uniform(-3, 3, 300), rng.uniform(3, 9, 300)
    floor = np.column_stack([x, 1.5 - 0.05 * z, z])
    boxes = np.column_stack(
        [rng.uniform(-1, 1, 120), rng.uniform(0.0, 1.2, 120), rng.uniform(4, 6, 120)]
    )
    return floor, boxes


def test_planar_initialisation_recovers_the_pose_of_a_floor_scene() -> None:
    """A floor explains the background by a homography; the essential matrix is not unique
    there, the homography's decomposition with the objects' tracks as witnesses is."""
    rng = np.random.default_rng(2)
    floor, boxes = floor_and_boxes(rng)
    T1 = to_matrix(np.array([0.0, 0.06, 0.0]), np.array([-0.5, 0.02, 0.1]))
    uv0, uv1 = project(np.eye(4), floor), project(T1, floor)
    uv0 += rng.normal(0, 0.3, uv0.shape)
    uv1 += rng.normal(0, 0.3, uv1.shape)
    every0 = np.concatenate([uv0, project(np.eye(4), boxes)])
    every1 = np.concatenate([uv1, project(T1, boxes)])
    result = initialise_planar(K_SMALL.matrix, uv0, uv1, every0, every1)
    assert result is not None
    rotation_deg, direction_deg = pose_errors_deg(result.T_cw, T1)
    assert rotation_deg < 0.3 and direction_deg < 3.0
    good = np.isfinite(result.xyz[:, 0])
    assert good.mean() > 0.9
    scale = np.median(floor[good, 2]) / np.median(result.xyz[good, 2])
    error = np.linalg.norm(result.xyz[good] * scale - floor[good], axis=1) / floor[good, 2]
    assert np.median(error) < 0.02


def test_planar_initialisation_refuses_a_pure_rotation() -> None:
    rng = np.random.default_rng(3)
    floor, boxes = floor_and_boxes(rng)
    turn = to_matrix(np.array([0.02, 0.08, 0.0]), np.zeros(3))
    every = np.concatenate([floor, boxes])
    result = initialise_planar(
        K_SMALL.matrix, project(np.eye(4), floor), project(turn, floor),
        project(np.eye(4), every), project(turn, every),
    )  # fmt: skip
    assert result is None


def test_mask_tracker_starts_its_map_on_a_planar_background_with_planar_initialisation() -> None:
    """``medium`` seed 1: with the objects labelled by the first edge result every background
    track lies on the floor (median homography residual about 1 px at 120 px of parallax), so
    the essential-matrix path alone never starts the map."""
    source = SyntheticSource("medium", seed=1, frames=30)
    started = {}
    for planar in (False, True):
        tracker = VoMaskTracker(source.intrinsics)
        tracker.vo.p = replace(tracker.vo.p, init_planar=planar)
        posed = {}
        for i in range(len(source)):
            frame = source.frame(i)
            tracker.predict(i, frame.image)
            if i == 0:
                tracker.update(i, frame.image, edge_masks(frame.truth, i))
            record = tracker.vo.frames.get(i)
            if record is not None and record.T_cw is not None:
                posed[i] = record.T_cw
        started[planar] = posed
    assert not started[False]
    posed = started[True]
    assert len(posed) >= 20
    rotation_deg, direction_deg = relative_motion_errors(source, posed)
    assert rotation_deg < 1.5 and direction_deg < 10.0


def test_vo_follows_the_synthetic_camera() -> None:
    """Seed 0 easy scene, medium motion, 45 frames: rotation error < 1.5 deg and translation
    direction error < 10 deg between the first and last localised frames."""
    source = SyntheticSource("easy", seed=0, motion="medium", frames=45)
    vo = VisualOdometry(PinholeCamera(source.intrinsics))
    posed = {}
    for i in range(len(source)):
        frame = vo.process(i, cv2.cvtColor(source.frame(i).image, cv2.COLOR_BGR2GRAY))
        if frame.T_cw is not None:
            posed[i] = frame.T_cw
    assert len(posed) >= 30 and vo.epoch == 0
    rotation_deg, direction_deg = relative_motion_errors(source, posed)
    assert rotation_deg < 1.5 and direction_deg < 10.0
    assert vo.map.size <= vo.map.capacity


def test_frame_records_are_kept_for_a_span_of_frame_indices() -> None:
    """Frames processed 16 indices apart: records older than ``history`` indices are dropped
    (the pinned one is kept), so a slow device holds fewer records, not older ones."""
    source = SyntheticSource("easy", seed=1, motion="slow", frames=400)
    vo = VisualOdometry(PinholeCamera(source.intrinsics), TrackingParams(history=60))
    vo.pinned = {16}
    for step in range(1, 25):
        vo.process(16 * step, cv2.cvtColor(source.frame(16 * step).image, cv2.COLOR_BGR2GRAY))
    newest = 16 * 24
    kept = set(vo.frames)
    recent = {i for i in kept if i > newest - 60}
    assert recent == {newest - 16 * k for k in range(4)}
    assert kept - recent <= {16} | ({vo._reference} if vo._reference is not None else set())
    assert 16 in kept


def _frame_record(index: int, xy: np.ndarray, gray: np.ndarray) -> VoFrame:
    uids = np.arange(len(xy), dtype=np.int64)
    return VoFrame(index=index, xy=xy.astype(np.float32),
                   rows=uids, uids=uids, gray=gray, small=(gray, gray[::2, ::2]))  # fmt: skip


def test_flow_across_a_gap_is_pre_aligned_by_the_shared_tracks() -> None:
    """A late edge result: the mask is 8 frames old and its object moved (32, -12) px. The
    tracks inside the mask give the shift, so the mask and image handed to the flow already sit
    where the object is now; on consecutive frames, and with tracks outside the mask only,
    nothing moves."""
    rng = np.random.default_rng(3)
    gray = rng.integers(0, 255, (240, 320), dtype=np.uint8)
    mask = np.zeros((240, 320), bool)
    mask[80:160, 100:180] = True
    inside = np.column_stack([rng.uniform(105, 175, 30), rng.uniform(85, 155, 30)])
    shift = np.array([32.0, -12.0])
    tracker = VoMaskTracker(CameraIntrinsics.guess(320, 240))
    old = _frame_record(10, inside, gray)
    now = _frame_record(18, inside + shift, gray)
    assert tracker._flow is not None
    moved_gray, moved = tracker._flow.align_across_gap(old, now, mask, None)
    expected = np.zeros_like(mask)
    expected[68:148, 132:212] = True
    assert iou(moved >= 0.5, expected) > 0.97
    assert np.array_equal(moved_gray[100:120, 150:170], gray[112:132, 118:138])
    next_frame = _frame_record(11, inside + shift, gray)
    _, unmoved = tracker._flow.align_across_gap(old, next_frame, mask, None)
    assert np.array_equal(unmoved, mask)
    far = inside + 200.0
    late = _frame_record(18, far + shift, gray)
    _, unmoved = tracker._flow.align_across_gap(_frame_record(10, far, gray), late, mask, None)
    assert np.array_equal(unmoved, mask)


def test_an_object_without_tracks_is_flowed_through_the_frames_of_a_gap() -> None:
    """A late edge result for a small object with no tracks of its own, moving 5 px a frame:
    no similarity can pre-align it across the 6-frame gap, and one flow across the gap loses
    it (its flow box barely reaches where it is now). Flowed frame by frame through the stored
    frames between, the mask lands on the object."""
    rng = np.random.default_rng(5)

    def texture(h: int, w: int) -> np.ndarray:
        noise = cv2.GaussianBlur(rng.integers(0, 255, (h, w)).astype(np.uint8), (0, 0), 3.0)
        return cv2.normalize(noise, None, 0, 255, cv2.NORM_MINMAX)

    background, patch = texture(240, 320), texture(32, 32)

    def frame_at(t: int) -> tuple[VoFrame, np.ndarray]:
        image, mask = background.copy(), np.zeros((240, 320), bool)
        x = 120 + 5 * t
        image[100:132, x : x + 32] = patch
        mask[100:132, x : x + 32] = True
        return _frame_record(t, np.zeros((0, 2)), image), mask

    frames = [frame_at(t) for t in range(7)]
    tracker = VoMaskTracker(CameraIntrinsics.guess(320, 240))
    for record, _ in frames[1:6]:
        tracker.vo.frames[record.index] = record
    (old, mask), (now, expected) = frames[0], frames[6]
    assert tracker._flow is not None
    tracker._flow.new_frame()
    gray, soft = tracker._flow.align_across_gap(old, now, mask, 32)
    assert np.array_equal(gray, frames[5][0].gray)  # the last frame before ``now``
    carried = tracker._flow.warp.warp(gray, now.gray, soft, 32) >= 0.5
    tracker._flow.new_frame()
    across = tracker._flow.warp.warp(old.gray, now.gray, mask, 32) >= 0.5
    assert iou(carried, expected) > 0.4 and iou(across, expected) < 0.2
    assert iou(carried, expected) > iou(across, expected) + 0.3


def test_contour_projection_of_a_plane_is_exact() -> None:
    """A square on the plane z = 4 m, camera moved 0.3 m right: the mask shifts by f * 0.3 / 4."""
    camera = PinholeCamera(K_SMALL)
    mask = np.zeros((480, 640), bool)
    mask[200:280, 300:380] = True
    feature_xy = np.array([[310, 210], [370, 210], [310, 270], [370, 270], [340, 240]], np.float64)
    T1 = to_matrix(np.zeros(3), np.array([-0.3, 0.0, 0.0]))
    projected = project_mask(mask, np.eye(4), T1, feature_xy, np.full(5, 4.0), camera)
    assert projected is not None
    expected = np.roll(mask, -round(500 * 0.3 / 4), axis=1)
    assert iou(projected.mask, expected) > 0.95
    assert projected.depth == pytest.approx(4.0)


def test_contour_depths_follow_a_slanted_face_beyond_its_features() -> None:
    """A face whose inverse depth rises steeply across the image (a near wall seen at a slant):
    its features lie up to 10 px inside the contour, whose depths come from the plane through
    their inverse depths, within 3 % of the truth, where the mean of the five nearest (the
    rule before) is 6-7 % off at the face's left and right edges."""
    from edgeis.client.transfer.mask_prediction import contour_depths, k_nearest

    def depth(xy: np.ndarray) -> np.ndarray:
        return 1.0 / (0.02 + 0.6 * xy[:, 0] / 640)

    rng = np.random.default_rng(3)
    features = np.column_stack([rng.uniform(310, 410, 60), rng.uniform(150, 330, 60)])
    edges = np.array([[300.0, 240.0], [300.0, 200.0], [420.0, 240.0], [360.0, 140.0]])
    truth = depth(edges)
    assert contour_depths(edges, features, depth(features)) == pytest.approx(truth, rel=0.03)
    nearest_mean = depth(features)[k_nearest(features, 5, edges)].mean(1)
    assert (abs(nearest_mean - truth) / truth)[:3].min() > 0.05
    few = contour_depths(edges, features[:3], depth(features[:3]))
    assert few == pytest.approx(np.full(4, depth(features[:3]).mean()))


def test_homography_fallback_and_hold() -> None:
    mask = np.zeros((100, 100), bool)
    mask[20:40, 20:40] = True
    src = np.random.default_rng(2).uniform(20, 40, (12, 2)).astype(np.float32)
    moved, method = transfer_2d(mask, src, src + np.float32([5, 3]))
    assert method == "homography" and iou(moved, np.roll(mask, (3, 5), (0, 1))) > 0.9
    assert transfer_2d(mask, src[:2], src[:2] + 4)[1] == "shift"
    assert transfer_2d(mask, src[:0], src[:0])[1] == "hold"


def test_textureless_object_uses_the_fallback() -> None:
    """An object with no corners has no points: the tracker records a non-VO method for it."""
    source = SyntheticSource("easy", seed=0, motion="medium", frames=8)
    tracker = VoMaskTracker(source.intrinsics)
    frames = [source.frame(i) for i in range(len(source))]
    flat = [f.image.copy() for f in frames]
    box = np.zeros((480, 640), bool)
    box[10:40, 10:40] = True
    for image in flat:
        image[box] = 128
    tracker.predict(0, flat[0])
    tracker.update(
        0,
        flat[0],
        [
            TrackedMask(
                instance_id=9, class_id=1, score=1.0, mask=box, source_frame=0, method="edge"
            )
        ],
    )
    for i in range(1, len(flat)):
        shown = tracker.predict(i, flat[i])
    assert tracker.support[9].method != "vo"
    assert shown[0].method != "vo"


def test_two_view_refinement_removes_small_baseline_rotation_error() -> None:
    """A 3 cm step sideways with 1 deg of pan: perturb the rotation by 0.3 deg (what an essential
    matrix from a minimal sample can be off by); the bundle adjustment, started from depths
    triangulated with the perturbed pose, lands where it lands from the true pose."""
    from edgeis.client.vo.initializer import refine_two_view, triangulate

    rng = np.random.default_rng(3)
    xyz = random_points(rng, 300)
    T1 = to_matrix(np.array([0.0, np.radians(1.0), 0.0]), np.array([-0.03, 0.0, 0.0]))
    uv0 = project(np.eye(4), xyz) + rng.normal(0, 0.1, (300, 2))
    uv1 = project(T1, xyz) + rng.normal(0, 0.1, (300, 2))

    def refine(start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        X = triangulate(K_SMALL.matrix, np.eye(4), start, uv0, uv1, min_angle_deg=0.0,
                        max_error_px=100.0)  # fmt: skip
        depth0 = np.where(np.isfinite(X[:, 2]) & (X[:, 2] > 0), X[:, 2], 5.0)
        return refine_two_view(K_SMALL.matrix, start, uv0, uv1, depth0, iterations=20)

    start = to_matrix(np.array([0.0, np.radians(1.3), 0.0]), np.array([-0.03, 0.0, 0.0]))
    refined, depths = refine(start)
    best, _ = refine(T1)
    assert angle_deg(start[:3, :3].T @ T1[:3, :3]) > 0.25
    assert angle_deg(refined[:3, :3].T @ T1[:3, :3]) < 0.05
    assert angle_deg(refined[:3, :3].T @ best[:3, :3]) < 0.005
    scale = np.median(xyz[:, 2] / depths)
    assert np.median(np.abs(depths * scale / xyz[:, 2] - 1)) < 0.05


def test_rotation_only_motion_has_no_parallax_beyond_a_homography() -> None:
    from edgeis.client.vo.odometry import homography_residual

    rng = np.random.default_rng(4)
    xyz = random_points(rng, 200)
    turn = to_matrix(np.array([0.0, np.radians(3.0), 0.0]), np.zeros(3))
    step = to_matrix(np.zeros(3), np.array([-0.3, 0.0, 0.0]))
    uv0 = project(np.eye(4), xyz)
    assert homography_residual(uv0, project(turn, xyz)) < 0.5
    assert homography_residual(uv0, project(step, xyz)) > 3.0


def test_mask_cut_by_the_border_is_extended_as_it_comes_into_view() -> None:
    """A plane at 4 m, a square cut by the left border; the camera moves left, so the square
    slides right by 500 * 0.4 / 4 = 50 px and 50 more columns of it come into view."""
    camera = PinholeCamera(K_SMALL)
    full = np.zeros((480, 740), bool)
    full[200:280, 40:180] = True  # the square in a wider virtual image, 100 px to the left
    seen, later = full[:, 100:], full[:, 50:690]
    feature_xy = np.array([[10, 210], [70, 210], [10, 270], [70, 270], [40, 240]], np.float64)
    T1 = to_matrix(np.zeros(3), np.array([0.4, 0.0, 0.0]))
    plain = project_mask(seen, np.eye(4), T1, feature_xy, np.full(5, 4.0), camera)
    extended = project_mask(seen, np.eye(4), T1, feature_xy, np.full(5, 4.0), camera, border_px=160)
    assert plain is not None and extended is not None
    assert iou(extended.mask, later) > 0.95
    assert iou(plain.mask, later) < 0.7


def test_degenerate_feature_sets_give_no_wild_warp() -> None:
    """Eight features on a thin line: a similarity, never a homography that blows the mask up."""
    from edgeis.client.transfer.homography import fit_homography

    mask = np.zeros((200, 200), bool)
    mask[90:100, 20:180] = True
    src = np.column_stack([np.linspace(30, 170, 8), np.full(8, 95.0)]).astype(np.float32)
    H = fit_homography(src, src + np.float32([4, 1]))
    assert H is not None and np.allclose(H[2], [0, 0, 1])
    moved, _ = transfer_2d(mask, src, src + np.float32([4, 1]))
    assert iou(moved, np.roll(mask, (1, 4), (0, 1))) > 0.9
    assert fit_homography(src, src * 2.0) is None  # area x4: refused


def test_mask_warp_is_the_full_image_warp() -> None:
    """warp_mask warps only where the mask lands; the result is the full-image warp's, also for
    a mask cut by the border (which goes on beyond it) and for one moved out of view."""
    from edgeis.client.transfer.homography import warp_mask

    rng = np.random.default_rng(3)
    boxes = [(300, 200, 80, 60), (0, 150, 90, 100), (560, 0, 80, 70), (250, 380, 100, 100)]
    for x, y, bw, bh in boxes:
        mask = np.zeros((480, 640), bool)
        mask[y : y + bh, x : x + bw] = True
        for _ in range(5):
            H = np.eye(3) + np.diag([rng.normal(0, 0.04), rng.normal(0, 0.04), 0.0])
            H[:2, 2] = rng.normal(0, 25, 2)
            H[0, 1], H[1, 0] = rng.normal(0, 0.03, 2)
            full = cv2.warpPerspective(
                mask.astype(np.uint8), H, (640, 480), flags=cv2.INTER_NEAREST,
                borderMode=cv2.BORDER_REPLICATE,
            ).astype(bool)  # fmt: skip
            assert np.array_equal(warp_mask(mask, H), full)
    mask = np.zeros((480, 640), bool)
    mask[200:260, 300:380] = True
    gone = np.array([[1.0, 0.0, 900.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    assert not warp_mask(mask, gone).any()


def test_contour_band_labels_match_the_full_image_labels() -> None:
    from edgeis.client.transfer.labels import label_image, label_points

    masks = []
    for k, (y, x) in enumerate([(40, 50), (60, 90)], start=1):
        m = np.zeros((160, 200), bool)
        m[y : y + 50, x : x + 60] = True
        masks.append(TrackedMask(instance_id=k, class_id=1, score=1.0, mask=m, source_frame=0,
                                 method="edge"))  # fmt: skip
    xy = np.random.default_rng(6).uniform(0, [199, 159], (500, 2)).astype(np.float32)
    full = label_image(masks, (160, 200))
    px = np.round(xy).astype(int)
    assert np.array_equal(label_points(masks, xy), full[px[:, 1], px[:, 0]])


def test_initial_pair_uses_object_parallax_when_the_background_is_far() -> None:
    """A far background (40-80 m) shows no parallax beyond a homography for a 0.3 m step; the
    near objects (3-8 m) do: with ``init_all_tracks`` the pair is taken with all tracks, by
    default (background only) it is not."""
    from edgeis.client.vo.frame import VoFrame

    rng = np.random.default_rng(7)
    far = random_points(rng, 150) * 10.0
    near = random_points(rng, 150)
    xyz = np.concatenate([far, near])
    step = to_matrix(np.array([0.0, np.radians(2.0), 0.0]), np.array([-0.3, 0.0, 0.0]))
    vo = VisualOdometry(PinholeCamera(K_SMALL), TrackingParams(init_all_tracks=True))

    def record(index: int, uv: np.ndarray) -> VoFrame:
        n = len(uv)
        rows = np.arange(n)
        small = (np.zeros((480, 640), np.uint8), np.zeros((240, 320), np.uint8))
        return VoFrame(index=index, xy=uv.astype(np.float32),
                       rows=rows, uids=rows, gray=small[0], small=small)  # fmt: skip

    ref, cur = record(0, project(np.eye(4), xyz)), record(5, project(step, xyz))
    i = np.arange(300)
    background = i < 150
    picked = vo._initial_pair(ref, cur, i, i, background)
    assert picked is not None and len(picked[0]) == 300
    assert vo._initial_pair(ref, ref, i, i, background) is None  # no motion: no pair
    only_far = vo._initial_pair(ref, cur, i[:150], i[:150], background[:150])
    assert only_far is None
    default = VisualOdometry(PinholeCamera(K_SMALL))
    assert default._initial_pair(ref, cur, i, i, background) is None


def test_corners_looked_for_in_a_box_are_the_whole_image_ones() -> None:
    """FastCornerDetector.detect with a box finds the corners a whole-image search finds under the
    same mask, in whole-image positions and buckets."""
    from edgeis.client.vo.features import FastCornerDetector, FeatureParams

    rng = np.random.default_rng(5)
    gray = cv2.GaussianBlur(rng.integers(0, 255, (240, 320), dtype=np.uint8), (3, 3), 0)
    detector = FastCornerDetector(FeatureParams(target=60, grid=(4, 4), fast_threshold=5))
    mask = np.zeros((240, 320), np.uint8)
    mask[60:130, 200:300] = 255
    whole = detector.detect(gray, mask, 60)
    box = (192, 52, 308, 138)
    boxed = detector.detect(gray, mask[52:138, 192:308], 60, box=box)
    assert len(whole) >= 12  # 4 per bucket of the 4 x 4 image grid, over the 4 it covers
    assert np.array_equal(whole, boxed)


def test_an_object_no_homography_fitted_is_not_fitted_again_until_the_next_result(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """On medium seed 1 the VO never starts (a planar floor), so every object takes the 2D
    path: a homography of its tracks, else flow. One that failed the homography keeps failing
    (fewer tracks, more deformation), so it is flowed without another fit until a new result."""
    import edgeis.client.transfer.homography as homography

    fitted: list[list[bool]] = []
    real_fit = homography.fit_homography

    def spy(*args, **kwargs):
        H = real_fit(*args, **kwargs)
        fitted[-1].append(H is not None)
        return H

    monkeypatch.setattr(homography, "fit_homography", spy)
    source = open_source("synthetic:medium:seed=1")
    tracker = VoMaskTracker(source.intrinsics)
    methods = []
    for i in range(13):
        frame = source.frame(i)
        fitted.append([])
        shown = tracker.predict(i, frame.image)
        methods.append({m.method for m in shown})
        if i % 10 == 0:
            tracker.update(i, frame.image, edge_masks(frame.truth, i))
    objects = len(edge_masks(source.frame(10).truth, 10))
    assert not tracker.vo.initialised
    assert len(fitted[1]) > sum(fitted[1]) > 0  # some fit, some do not
    for t in range(2, 10):
        assert len(fitted[t]) == sum(fitted[t - 1])  # only those that fitted last frame
    assert len(fitted[11]) == objects  # a new result: every object is fitted again
    assert "flow" in methods[5] and "homography" in methods[5]


def test_the_half_resolution_flow_budget_goes_to_the_smallest_objects_first(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Objects are carried smallest first, so a frame's half-resolution flow budget is spent
    on the small masks (a quarter-resolution flow blurs those most), whatever their order in
    the edge result."""
    import edgeis.client.flow_warp as flow
    import edgeis.client.transfer.homography as homography

    boxes: list[list[tuple[int, bool]]] = []  # per frame: (box px, given half or full resolution)
    scales: list[int] = []
    real_flow, real_dis = flow.RoiFlowWarp._flow, flow._dis

    def spy_dis(dis, finest_scale, a, b):
        scales.append(finest_scale)
        return real_dis(dis, finest_scale, a, b)

    def spy_flow(self, cur, prev, full=False):
        result = real_flow(self, cur, prev, full)
        boxes[-1].append((cur.size, scales[-1] != flow.COARSE_SCALE))  # half or full resolution
        return result

    monkeypatch.setattr(flow, "_dis", spy_dis)
    monkeypatch.setattr(flow.RoiFlowWarp, "_flow", spy_flow)
    monkeypatch.setattr(homography, "fit_homography", lambda *a, **k: None)  # all flowed
    source = open_source("synthetic:medium:seed=1")
    tracker = VoMaskTracker(source.intrinsics)
    assert tracker._flow is not None
    tracker._flow.warp.fine_area_px = 20_000
    frame = source.frame(0)
    tracker.predict(0, frame.image)
    largest_first = sorted(edge_masks(frame.truth, 0), key=lambda m: -int(m.mask.sum()))
    tracker.update(0, frame.image, largest_first)
    for i in range(1, 6):
        boxes.append([])
        tracker.predict(i, source.frame(i).image)
        fine = [size for size, half in boxes[-1] if half]
        coarse = [size for size, half in boxes[-1] if not half]
        assert fine and coarse, boxes[-1]  # the budget holds some boxes, not all
        assert max(fine) <= min(coarse)


def _texture(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    """(H, W, 3) uint8 blocky random texture: corners everywhere for the trackers."""
    blocks = rng.integers(0, 256, (height // 6 + 1, width // 6 + 1, 3), dtype=np.uint8)
    return cv2.resize(blocks, None, fx=6, fy=6, interpolation=cv2.INTER_NEAREST)[:height, :width]


def _tinted(texture: np.ndarray, channel: int) -> np.ndarray:
    """``texture`` with one BGR channel raised into 160-245 and the others lowered into 0-85:
    a texture of one hue, for the colour models."""
    out = texture // 3
    out[..., channel] = 160 + texture[..., channel] // 3
    return out


def _slide_over_neighbour(
    tracker: VoMaskTracker, faces: tuple[np.ndarray, np.ndarray, np.ndarray],
    moving_id: int, still_id: int,
) -> tuple[dict[int, np.ndarray], np.ndarray, np.ndarray]:  # fmt: skip
    """One square sliding 6 px a frame over its still neighbour for 9 frames, a static camera,
    ``faces`` the (background, still, moving) textures; the edge result of frame 0 labels
    both. The last frame's shown masks by id, the moving square and the still one's visible
    part."""
    background, still_face, moving_face = faces
    still = np.zeros((480, 640), bool)
    still[180:300, 320:440] = True
    shown: dict[int, np.ndarray] = {}
    for i in range(9):
        moving = np.zeros((480, 640), bool)
        moving[170:310, 170 + 6 * i : 310 + 6 * i] = True
        image = background.copy()
        image[still] = still_face[still]
        image[moving] = np.roll(moving_face, 6 * i, axis=1)[moving]
        shown = {m.instance_id: m.mask for m in tracker.predict(i, image)}
        if i == 0:
            tracker.update(0, image, [
                TrackedMask(instance_id=k, class_id=1, score=1.0, mask=m, source_frame=0,
                            method="edge")
                for k, m in ((moving_id, moving), (still_id, still))
            ])  # fmt: skip
    return shown, moving, still & ~moving


def test_a_thin_bar_carried_by_flow_keeps_its_mask() -> None:
    """A bar 4 px tall, coloured unlike the textured background, slides 4 px a frame under a
    still camera: flow carries it, and its colour model's blur scales with its thickness, so
    the colours hold the bar rather than wash it into the background (mean IoU 0.80 over nine
    frames; 0.57 with the blur at its 3 px for every object)."""
    rng = np.random.default_rng(3)
    background, face = _texture(rng, 480, 640), _texture(rng, 480, 640)
    tracker = VoMaskTracker(K_SMALL)
    ious = []
    for i in range(10):
        bar = np.zeros((480, 640), bool)
        bar[200:204, 150 + 4 * i : 300 + 4 * i] = True
        image = background.copy()
        image[bar] = np.roll(face, 4 * i, axis=1)[bar] // 2 + np.array([0, 0, 128], np.uint8)
        shown = {m.instance_id: m.mask for m in tracker.predict(i, image)}
        if i == 0:
            tracker.update(0, image, [TrackedMask(instance_id=1, class_id=1, score=1.0, mask=bar,
                                                  source_frame=0, method="edge")])  # fmt: skip
        else:
            assert tracker.support[1].method == "flow"
            ious.append(iou(shown[1], bar) if 1 in shown else 0.0)
    assert np.mean(ious) > 0.7


@pytest.mark.parametrize("colour_rule", [True, False])
def test_an_overlap_no_tracks_decide_goes_to_the_object_whose_colours_it_shows(
    monkeypatch: pytest.MonkeyPatch, colour_rule: bool
) -> None:
    """Where the tracks in an overlap of two masks without depth decide nothing (here the
    track rule is switched off), the overlap goes to the object whose colour model takes its
    pixels for its own: a red square sliding over a blue one shows red there, which the blue
    square's model learnt as the background around it. Both are carried by homographies,
    which no colour refines; without the colour rule the square behind keeps the overlap."""
    from edgeis.client.transfer import tracker as tracker_module

    monkeypatch.setattr(tracker_module, "OVERLAP_MIN_TRACKS", 10**9)
    if not colour_rule:
        monkeypatch.setattr(tracker_module, "OVERLAP_COLOUR_MARGIN", 2.0)
    rng = np.random.default_rng(5)
    background, still_face, moving_face = (_texture(rng, 480, 640) for _ in range(3))
    faces = (_tinted(background, 1), _tinted(still_face, 0), _tinted(moving_face, 2))
    tracker = VoMaskTracker(K_SMALL, flow_fallback=False)  # no colour refinement of masks
    shown, moving, visible = _slide_over_neighbour(tracker, faces, 1, 2)
    assert {tracker.support[k].method for k in (1, 2)} == {"homography"}
    assert iou(shown[1], moving) > 0.9
    assert (iou(shown[2], visible) > 0.9) is colour_rule


@pytest.mark.parametrize(("moving_id", "still_id"), [(1, 2), (2, 1)])
def test_an_overlap_of_masks_without_depth_goes_to_the_object_whose_tracks_lie_there(
    moving_id: int, still_id: int
) -> None:
    """A static camera gives the VO no depth, so both objects are carried in 2D. One square
    slides 6 px a frame over its still neighbour; where the carried masks overlap, the tracks
    there are the moving square's, so the overlap is cut from the square behind it (without
    the rule the one behind keeps its whole square: IoU 0.7 against what is left of it)."""
    rng = np.random.default_rng(5)
    faces = tuple(_texture(rng, 480, 640) for _ in range(3))
    tracker = VoMaskTracker(K_SMALL)
    shown, moving, visible = _slide_over_neighbour(tracker, faces, moving_id, still_id)
    assert tracker.support[still_id].method != "vo" and tracker.support[moving_id].method != "vo"
    assert iou(shown[still_id], visible) > 0.9
    assert iou(shown[moving_id], moving) > 0.9
