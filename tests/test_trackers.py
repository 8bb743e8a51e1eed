"""The MaskTracker contract of every tracker: a known translation, late updates, bad input."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from edgeis.camera import CameraIntrinsics
from edgeis.client.flow_warp import COARSE_SCALE, _dis, mask_box
from edgeis.client.interfaces import TrackedMask
from edgeis.client.trackers import TRACKERS, build_tracker
from edgeis.client.trackers.flow import FlowTracker
from edgeis.client.trackers.kcf import KcfTracker
from edgeis.client.trackers.replay import HISTORY_FRAMES
from edgeis.client.transfer.labels import padded_box
from edgeis.scoring import iou

H, W = 240, 320
INTRINSICS = CameraIntrinsics.guess(W, H)


def textured(seed: int = 0) -> np.ndarray:
    """(H + 80, W + 80, 3) uint8 smooth random texture, wider than a frame so it can slide."""
    rng = np.random.default_rng(seed)
    small = rng.integers(0, 255, ((H + 80) // 4, (W + 80) // 4, 3), dtype=np.uint8)
    import cv2

    return cv2.GaussianBlur(
        cv2.resize(small, (W + 80, H + 80), interpolation=cv2.INTER_CUBIC), (3, 3), 0
    )


def scene(shift: int, base: np.ndarray, patch: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A frame where a textured square slides ``shift`` px right over a static background."""
    image = base[40 : 40 + H, 40 : 40 + W].copy()
    x0, y0 = 100 + shift, 80
    image[y0 : y0 + 60, x0 : x0 + 60] = patch
    mask = np.zeros((H, W), bool)
    mask[y0 : y0 + 60, x0 : x0 + 60] = True
    return image, mask


def edge(mask: np.ndarray, frame: int) -> TrackedMask:
    return TrackedMask(
        instance_id=1, class_id=1, score=1.0, mask=mask, source_frame=frame, method="edge"
    )


@pytest.mark.parametrize("name", [n for n in TRACKERS if n != "hold"])
def test_follows_a_known_translation(name: str) -> None:
    base = textured(0)
    patch = textured(1)[:60, :60]
    tracker = build_tracker(name, intrinsics=INTRINSICS)
    image, mask = scene(0, base, patch)
    tracker.predict(0, image)
    tracker.update(0, image, [edge(mask, 0)])
    for i in range(1, 9):
        image, mask = scene(3 * i, base, patch)
        shown = tracker.predict(i, image)
    assert len(shown) == 1 and shown[0].instance_id == 1 and shown[0].source_frame == 0
    assert shown[0].mask.shape == (H, W) and shown[0].mask.dtype == bool
    held = iou(scene(0, base, patch)[1], mask)
    score = iou(shown[0].mask, mask)
    # DIS smooths the flow across the patch's sharp border, so the warped mask erodes.
    floor = 0.55 if name == "flow" else 0.8
    assert score > max(floor, held + 0.15), name


@pytest.mark.parametrize("name", TRACKERS)
def test_late_update_and_degenerate_frames(name: str) -> None:
    base = textured(2)
    patch = textured(3)[:60, :60]
    tracker = build_tracker(name, intrinsics=INTRINSICS)
    frames = [scene(2 * i, base, patch) for i in range(6)]
    for i in range(4):
        tracker.predict(i, frames[i][0])
    tracker.update(1, frames[1][0], [edge(frames[1][1], 1)])  # an older frame's result
    tracker.update(0, frames[0][0], [edge(frames[0][1], 0)])  # older still: ignored
    shown = tracker.predict(4, frames[4][0])
    assert [m.source_frame for m in shown] == [1]
    black = np.zeros((H, W, 3), np.uint8)
    garbage = np.random.default_rng(5).integers(0, 255, (H, W, 3), dtype=np.uint8)
    for index, image in ((5, black), (6, garbage), (7, black)):
        for m in tracker.predict(index, image):
            assert m.mask.shape == (H, W)
    tracker.update(8, black, [])  # empty result: nothing to show
    assert tracker.predict(9, black) == []
    empty = edge(np.zeros((H, W), bool), 10)
    tracker.update(10, black, [empty])
    assert not any(m.mask.any() for m in tracker.predict(11, black))


def test_replay_history_is_bounded_by_frame_indices_not_by_count() -> None:
    """A device that skips frames (indices 16 apart) keeps only the grey frames of the last
    ``HISTORY_FRAMES`` indices, so its memory is bounded in camera time, not frames processed."""
    base = textured(6)
    patch = textured(7)[:60, :60]
    tracker = FlowTracker()
    for step in range(40):
        tracker.predict(16 * step, scene(step % 8, base, patch)[0])
    kept = sorted(tracker._grays)
    assert kept[-1] == 16 * 39 and kept[0] > 16 * 39 - HISTORY_FRAMES
    assert len(kept) == -(-HISTORY_FRAMES // 16)


def test_kcf_tracks_a_shifting_patch() -> None:
    base = textured(4)
    kcf = KcfTracker()
    kcf.init(base[40 : 40 + H, 40 : 40 + W, 0], (160.0, 120.0, 50.0, 50.0))
    for i in range(1, 6):
        cx, cy, _, _ = kcf.track(base[40 : 40 + H, 40 - 2 * i : 40 - 2 * i + W, 0])
    assert abs(cx - 170.0) < 1.5 and abs(cy - 120.0) < 1.5


def test_kcf_follows_a_thin_box_moving_along_its_long_side() -> None:
    """A 6 x 120 px box has a non-square template (8 x 64 cells): vertical motion is measured
    in the template's own vertical cells, not its horizontal ones."""
    base = textured(4)
    kcf = KcfTracker()
    kcf.init(base[40 : 40 + H, 40 : 40 + W, 0], (160.0, 120.0, 6.0, 120.0))
    for i in range(1, 6):
        cx, cy, _, _ = kcf.track(base[40 + 3 * i : 40 + 3 * i + H, 40 : 40 + W, 0])
    assert abs(cy - 105.0) < 2.0 and abs(cx - 160.0) < 1.5


def test_unknown_tracker_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown tracker"):
        build_tracker("nope", intrinsics=INTRINSICS)


def test_roi_flow_follows_a_translation_and_an_object_entering_the_view() -> None:
    from edgeis.client.flow_warp import RoiFlowWarp, to_gray

    base, patch = textured(6), textured(7)[:60, :60]
    warp = RoiFlowWarp()
    (a, mask_a), (b, mask_b) = scene(0, base, patch), scene(4, base, patch)
    moved = warp.warp(to_gray(a), to_gray(b), mask_a) >= 0.5
    assert iou(moved, mask_b) > 0.85 and iou(moved, mask_b) > iou(mask_a, mask_b) + 0.05
    # A textured square cut by the left border sliding right: the part coming in is predicted.
    wide = textured(8)
    cut = np.zeros((H, W), bool)
    cut[80:140, :30] = True
    grey = to_gray(wide)
    frame_a, frame_b = grey[40 : 40 + H, 70 : 70 + W], grey[40 : 40 + H, 64 : 64 + W]
    entered = np.zeros((H, W), bool)
    entered[80:140, :36] = True
    carried = warp.warp(np.ascontiguousarray(frame_a), np.ascontiguousarray(frame_b), cut) >= 0.5
    assert iou(carried, entered) > 0.9


def test_edgeis_2d_carries_every_object_in_2d() -> None:
    """On a static scene the VO carries objects through 3D ("vo"); the 2D variant runs the same
    VO but carries them by homography or flow only, and as well."""
    from edgeis.datasets import SyntheticSource
    from edgeis.evaluation.transfer_eval import evaluate_transfer

    source = SyntheticSource("easy", seed=0, motion="medium", frames=40)
    full = evaluate_transfer(
        source, build_tracker("edgeis", intrinsics=source.intrinsics), interval=10
    )
    flat = evaluate_transfer(
        source, build_tracker("edgeis-2d", intrinsics=source.intrinsics), interval=10
    )
    assert full.methods.get("vo", 0) > 0
    assert flat.tracker == "edgeis-2d"
    assert not {"vo", "vo-object"} & set(flat.methods)
    assert flat.mean_iou > full.mean_iou - 0.05


def _reference_box(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    """(x0, y0, x1, y1), end exclusive, of ``mask``'s true pixels, from numpy."""
    ys, xs = np.nonzero(mask)
    if not len(xs):
        return None
    return int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1


@pytest.mark.parametrize("dtype", [bool, np.float32])
def test_mask_boxes_bound_the_mask(dtype: type) -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        mask = np.zeros((120, 160), bool)
        x, y = rng.integers(0, 150), rng.integers(0, 110)
        mask[y : y + rng.integers(1, 40), x : x + rng.integers(1, 40)] = True
        soft = mask.astype(dtype)
        x0, y0, x1, y1 = _reference_box(mask)
        assert padded_box(soft, 0) == (x0, y0, x1, y1)
        assert padded_box(soft, 5) == (
            max(0, x0 - 5),
            max(0, y0 - 5),
            min(160, x1 + 5),
            min(120, y1 + 5),
        )
        bx0, by0, bx1, by1 = mask_box(soft * 0.6 if dtype is np.float32 else soft, 8)
        assert bx0 <= x0 and by0 <= y0 and bx1 >= x1 and by1 >= y1
    empty = np.zeros((120, 160), dtype)
    assert padded_box(empty, 3) is None
    assert mask_box(empty, 8) is None
    assert mask_box(np.full((120, 160), 0.4, np.float32), 8) is None  # under 0.5 is outside


def test_dis_flow_keeps_its_finest_scale_after_a_small_box() -> None:
    # OpenCV lowers a DIS object's stored finest scale for an image too small for it (a 40 px
    # box takes scale 2 to 0); the flow warp must not run every later box at that scale.
    rng = np.random.default_rng(0)
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST)
    small = rng.integers(0, 255, (40, 40), dtype=np.uint8)
    large = rng.integers(0, 255, (240, 320), dtype=np.uint8)
    assert _dis(dis, COARSE_SCALE, small, small).shape == (40, 40, 2)
    flow = _dis(dis, COARSE_SCALE, large, large)
    assert flow.shape == (240, 320, 2)
    assert dis.getFinestScale() == COARSE_SCALE


def test_roi_flow_forward_backward_check_is_small_where_the_flow_is_right() -> None:
    """On a textured square sliding over a static background the two flows agree on the square
    and on the background; they disagree on the strip the square uncovered (it was hidden in
    the previous frame); the checked warp carries the mask as the plain one does."""
    from edgeis.client.flow_warp import RoiFlowWarp, to_gray

    base, patch = textured(6), textured(7)[:60, :60]
    (a, mask_a), (b, _) = scene(0, base, patch), scene(8, base, patch)
    plain = RoiFlowWarp().warp(to_gray(a), to_gray(b), mask_a)
    soft, error = RoiFlowWarp().warp_checked(to_gray(a), to_gray(b), mask_a)
    assert np.array_equal(soft, plain) and error.shape == mask_a.shape
    inner = np.zeros_like(mask_a)
    inner[90:130, 118:148] = True  # well inside the square at shift 8
    uncovered = np.zeros_like(mask_a)
    uncovered[85:135, 100:107] = True  # the square's old left edge, background now
    # The forward flow runs at a quarter resolution: a pixel's disagreement where both flows
    # are right is under a pixel.
    assert np.median(error[inner]) < 1.0
    assert np.median(error[uncovered]) > 2 * max(np.median(error[inner]), 0.5)


def test_edge_aware_filter_moves_a_mask_edge_onto_the_image_edge() -> None:
    """A mask two pixels off a sharp intensity edge ends up closer to the edge; a mask too small
    for the filter's window comes back as it was."""
    from edgeis.client.transfer.appearance import edge_aware

    gray = np.full((240, 320), 40, np.uint8)
    gray[60:180, 80:240] = 200
    truth = gray > 100
    off = np.zeros_like(truth)
    off[62:182, 82:242] = True
    snapped = edge_aware(gray, off) >= 0.5
    assert iou(snapped, truth) > iou(off, truth) + 0.01
    tiny = np.zeros_like(truth)
    tiny[10:18, 10:18] = True
    assert np.array_equal(edge_aware(gray, tiny) >= 0.5, tiny)


def test_a_small_object_is_flowed_at_full_resolution_and_spends_four_times_its_box(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import edgeis.client.flow_warp as flow_warp

    scales: list[int] = []
    real = flow_warp._dis

    def spy(dis: cv2.DISOpticalFlow, finest_scale: int, a: np.ndarray, b: np.ndarray):
        scales.append(finest_scale)
        return real(dis, finest_scale, a, b)

    monkeypatch.setattr(flow_warp, "_dis", spy)
    base, patch = textured(6), textured(7)[:60, :60]
    (a, mask_a), (b, _) = scene(0, base, patch), scene(4, base, patch)
    gray_a, gray_b = flow_warp.to_gray(a), flow_warp.to_gray(b)
    warp = flow_warp.RoiFlowWarp(fine_area_px=10**6)
    thin = np.zeros((H, W), bool)
    thin[80:140, 100 : 100 + flow_warp.FULL_RES_SIDE_PX - 1] = True  # narrower than the limit
    warp.warp(gray_a, gray_b, thin)
    box = flow_warp.mask_box(thin, warp.margin)
    assert box is not None
    spent = 4 * (box[2] - box[0]) * (box[3] - box[1])
    assert scales == [0] and warp._fine_left == 10**6 - spent
    wide = np.zeros((H, W), bool)
    wide[80 : 80 + flow_warp.FULL_RES_SIDE_PX, 60:260] = True  # as wide as the limit
    warp.warp(gray_a, gray_b, wide)
    assert scales == [0, flow_warp.FINE_SCALE]
    assert iou(warp.warp(gray_a, gray_b, mask_a) >= 0.5, scene(4, base, patch)[1]) > 0.85
