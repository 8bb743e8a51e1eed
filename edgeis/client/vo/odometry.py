"""The per-frame VO loop (III-B): features, tracks, camera pose, new points, a bounded map.

Each frame: the previous frame's features are followed by LK (``features.track_lk``), each
search started where its track's last step takes it (a track seen once moves with the median of
the others, as a turning camera moves the whole image), extending their tracks, and new corners
(found at half resolution) fill the places without one; the camera pose is solved by PnP
RANSAC on the background tracks that have 3D points and refined (``pose``); tracks seen from
two poses with enough parallax get 3D points (monocular scale follows from the initial pair);
stale tracks are culled.

The VO keeps its map when a frame has too few points for a pose. First the background points
of the map's best-supported keyframe that the frame no longer tracks are looked for again by LK,
each started where the constant-velocity pose projects it (relocalisation: after a covered lens
or a blur every track is lost, but the points are still in view). Failing that, the frame is
posed from the two-view geometry of the tracks it shares with the last posed frame, at the map's
scale (a bridge: the map ran out of points while its tracks lived on). Only ``lost_after``
frames in a row that share too few tracks with any posed frame drop the map.

Before the map exists (or after it was dropped) the initialiser waits for a frame with enough
parallax to a reference frame: parallax that no homography explains (a pure rotation gives no
depth and lets the essential matrix confuse rotation with translation) starts the map from the
essential matrix; parallax that one does (a planar background seen from two places) starts it
from the homography's decomposition, when one of its solutions clearly beats the others
(``initializer.initialise_planar``) and either ``init_planar`` is set or the reference is
about to lose its tracks, which would leave every frame since it without a pose. The frames
it waited through are then posed on the new map.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import cv2
import numpy as np

from edgeis.client.vo.features import (
    LK_SCALE,
    FastCornerDetector,
    FeatureParams,
    lk_image,
    track_lk,
)
from edgeis.client.vo.frame import VoFrame
from edgeis.client.vo.initializer import (
    TwoViewResult,
    initialise,
    initialise_planar,
    triangulate,
)
from edgeis.client.vo.map import UNLABELLED, TrackMap
from edgeis.client.vo.pinhole import PinholeCamera, invert, transform
from edgeis.client.vo.pose import PoseResult, centre, solve_pose
from edgeis.client.vo.timing import StageClock
from edgeis.configspec import check_settings, setting


@dataclass(frozen=True)
class TrackingParams:
    """The VO loop's knobs (the ``[vo]`` table of the client config)."""

    min_spacing_px: int = setting(8, min=0, help="new corners keep this far from tracked ones")
    top_up_share: float = setting(
        0.2, min=0, max=1,
        help="new corners are detected once this share of the features' target is missing",
    )  # fmt: skip
    init_parallax_px: float = setting(
        14.0, min=0, help="median track displacement that starts the map"
    )
    init_residual_px: float = setting(
        3.0, min=0,
        help="median distance of the tracks from the best homography of the pair above which "
        "the essential matrix starts the map (with init_parallax_px: parallax that a rotation "
        "or a plane cannot explain)",
    )  # fmt: skip
    init_all_tracks: bool = setting(
        False, help="also start from object tracks when the background shows no parallax"
    )
    init_planar: bool = setting(
        False,
        help="under init_residual_px, start from the homography's decomposition (a planar "
        "background: a floor, a table top; without it such a scene never starts the map; a "
        "rotation fails it for want of parallax). Off by default: the map it starts carries "
        "objects by contour projection, which transfers masks worse than the 2D path it "
        "replaces, though at less device time on planar scenes (edgeis transfer-eval; "
        "docs/design-notes.md); on for a device that needs poses on a table top",
    )
    init_planar_below: int = setting(
        120, min=0,
        help="shared tracks under which the homography start is tried with init_planar off "
        "all the same: the reference is about to be lost, as in a fast walk past a wall at "
        "10 fps (at 160 it also started the floor of synthetic:medium seed 1 at 30 fps, whose "
        "masks then transferred worse)",
    )  # fmt: skip
    init_min_tracks: int = setting(
        80, min=5, help="tracks shared with the reference frame needed to try"
    )
    lost_after: int = setting(
        3, min=1,
        help="frames in a row without a pose and with too few tracks shared with a posed frame "
        "to bridge from before the map is dropped",
    )  # fmt: skip
    refind_below: int = setting(
        40, min=0, help="pose inliers under which a keyframe's lost points are looked for again"
    )
    history: int = setting(
        60, min=1,
        help="how far back frames are kept, in frame indices (camera frames, so a device that "
        "skips frames keeps fewer records, not older ones; pinned frames and the reference are "
        "kept regardless)",
    )  # fmt: skip
    triangulate_min_angle_deg: float = setting(
        1.5, min=0, max=90, unit="deg", help="parallax of new points"
    )
    features: FeatureParams = setting(
        factory=FeatureParams, flag="features-", help="the corners the VO tracks"
    )

    def __post_init__(self) -> None:
        check_settings(self)


MIN_REFIND = 12  # lost map points worth an LK call to look for again
MIN_SCALE_POINTS = 5  # shared tracks with points that set a bridged pose's scale


def _spread(use: np.ndarray, values: np.ndarray) -> np.ndarray:
    """(len(use),) bool: ``values`` where ``use`` is True, False elsewhere."""
    out = np.zeros(len(use), bool)
    out[use] = values
    return out


def homography_residual(uv0: np.ndarray, uv1: np.ndarray) -> float:
    """Median pixel distance of (N, 2) ``uv1`` from (N, 2) ``uv0`` mapped by their RANSAC
    homography (inf when none fits)."""
    H, _ = cv2.findHomography(uv0, uv1, cv2.RANSAC, 3.0, maxIters=200)
    if H is None:
        return float("inf")
    mapped = cv2.perspectiveTransform(uv0.reshape(-1, 1, 2).astype(np.float64), H).reshape(-1, 2)
    return float(np.median(np.linalg.norm(mapped - uv1, axis=1)))


class VisualOdometry:
    """Monocular VO over a stream of grey frames; poses are world -> camera, world = first
    frame of the initial pair, scale = its median depth 1."""

    def __init__(self, camera: PinholeCamera, params: TrackingParams | None = None) -> None:
        self.camera = camera
        self.p = params or TrackingParams()
        self.extractor = FastCornerDetector(self.p.features)
        self.map = TrackMap()
        self.frames: OrderedDict[int, VoFrame] = OrderedDict()
        self.pinned: set[int] = set()
        self.initialised = False
        self._reference: int | None = None
        self._failures = 0
        self.epoch = 0
        self.last: VoFrame | None = None
        self.clock = StageClock()

    def process(self, index: int, gray: np.ndarray) -> VoFrame:
        """Track frame ``index`` (newer than every frame before); returns its record."""
        with self.clock.stage("features"):
            frame, prev = self._track_features(index, gray)
        self._remember(frame)
        with self.clock.stage("pose"):
            if self.initialised:
                self._localise(frame, prev)
            if not self.initialised:
                self._try_initialise(frame)
            if frame.T_cw is not None:
                self._triangulate_new(frame)
            self.map.cull(index)
        self.last = frame
        return frame

    def _track_features(self, index: int, gray: np.ndarray) -> tuple[VoFrame, VoFrame | None]:
        """The record of frame ``index``: the previous frame's features followed by LK, new
        corners where they are missing; and the previous frame's record."""
        prev = self.last
        small = lk_image(gray)
        xy = np.zeros((0, 2), np.float32)
        rows = uids = np.zeros(0, np.int64)
        if prev is not None and len(prev.xy) and prev.gray.shape == gray.shape:
            keep = self.map.valid(prev.rows, prev.uids)
            guess = prev.xy[keep] + self._motion(prev.rows[keep]) * max(1, index - prev.index)
            moved, ok = track_lk(prev.small, small, prev.xy[keep], guess)
            xy, rows, uids = moved[ok], prev.rows[keep][ok], prev.uids[keep][ok]
            self.map.observe(index, rows, xy)
        missing = self.p.features.target - len(xy)
        if missing > self.p.features.target * self.p.top_up_share:
            # Corners are found at half resolution (a quarter of the cost); LK refines tracks
            # at full resolution from there.
            half = small[1]
            free = self._free_mask(half.shape, xy * LK_SCALE, self.p.min_spacing_px // 2)
            new = self.extractor.detect(half, free, missing) / LK_SCALE
            new_rows, new_uids = self.map.new_tracks(index, new)
            xy = np.concatenate([xy, new[: len(new_rows)]])
            rows = np.concatenate([rows, new_rows])
            uids = np.concatenate([uids, new_uids])
        frame = VoFrame(index=index, xy=xy, rows=rows, uids=uids, gray=gray, small=small)
        return frame, prev

    def _motion(self, rows: np.ndarray) -> np.ndarray:
        """(N, 2) expected pixel motion per frame of tracks ``rows``, NaN for none: a
        background track's last step, or for one seen once (no step yet) the median step of
        the others (a camera's turn moves the whole image). Tracks on objects get none: an
        object's motion changes with its own, and LK from the last position follows it best."""
        velocity = self.map.velocity[rows].copy()
        labels = self.map.label[rows]
        background = (labels == 0) | (labels == UNLABELLED)
        fresh = self.map.seen[rows] < 2
        stepped = background & ~fresh
        if stepped.any():
            velocity[background & fresh] = np.median(velocity[stepped], axis=0)
        velocity[~background] = np.nan
        return velocity

    def add_features(self, index: int, xy: np.ndarray) -> int:
        """Start tracks at (N, 2) pixels of stored frame ``index`` and carry them by LK through
        the stored frames after it (a late edge result adds object features this way).

        Returns how many tracks were started.
        """
        frame = self.frames.get(index)
        if frame is None or len(xy) == 0:
            return 0
        rows, uids = self.map.new_tracks(index, xy)
        xy = xy[: len(rows)]
        self._append(frame, xy, rows, uids)
        previous = frame
        for later in [f for i, f in self.frames.items() if i > index]:
            moved, ok = track_lk(previous.small, later.small, xy)
            xy, rows, uids = moved[ok], rows[ok], uids[ok]
            if len(xy) == 0:
                break
            self.map.observe(later.index, rows, xy)
            self._append(later, xy, rows, uids)
            previous = later
        return len(xy)

    @staticmethod
    def _free_mask(shape: tuple[int, int], xy: np.ndarray, s: int) -> np.ndarray:
        """(H, W) uint8, 255 where a new corner may start: grid cells of ``s`` pixels holding
        no feature of (N, 2) ``xy`` (and their neighbours clear of it)."""
        h, w = shape
        cells = np.full((-(-h // s), -(-w // s)), 255, np.uint8)
        if len(xy):
            c = np.clip((xy // s).astype(int), 0, [cells.shape[1] - 1, cells.shape[0] - 1])
            cells[c[:, 1], c[:, 0]] = 0
            cells = cv2.erode(cells, np.ones((3, 3), np.uint8))
        size = (cells.shape[1] * s, cells.shape[0] * s)
        return cv2.resize(cells, size, interpolation=cv2.INTER_NEAREST)[:h, :w]

    @staticmethod
    def _append(frame: VoFrame, xy: np.ndarray, rows: np.ndarray, uids: np.ndarray) -> None:
        frame.xy = np.concatenate([frame.xy, xy.astype(np.float32)])
        frame.rows = np.concatenate([frame.rows, rows])
        frame.uids = np.concatenate([frame.uids, uids])

    # -- stages -------------------------------------------------------------------------------

    def _localise(self, frame: VoFrame, prev: VoFrame | None) -> None:
        """Pose ``frame`` on the map: PnP on its background points; with too few of them, first
        the map points its tracks lost are looked for again (``_refind``), then the motion
        from the last posed frame is measured on the shared tracks (``_bridge``). Only when
        all of that fails for ``lost_after`` frames is the map dropped."""
        prior = self._constant_velocity(frame.index)
        result = self._solve(frame, prior)
        weak = result is None or int(result.inliers.sum()) < self.p.refind_below
        if weak and self._refind(frame, prior):
            result = self._solve(frame, prior) or result
        if result is not None:
            self._accept(frame, result)
            return
        bridged = self._bridge(frame)
        if bridged:
            self._failures = 0
            return
        if bridged is None:  # no posed frame shares enough tracks to bridge from later
            self._failures += 1
        if self._failures >= self.p.lost_after:
            self.initialised = False
            self.map.reset_points()
            self.epoch += 1
            self._reference = frame.index

    def _background_points(self, frame: VoFrame) -> np.ndarray:
        """(N,) bool: features of ``frame`` on live background tracks with a 3D point."""
        valid = self.map.valid(frame.rows, frame.uids)
        labels = self.map.label[frame.rows]
        background = (labels == 0) | (labels == UNLABELLED)
        return valid & background & np.isfinite(self.map.xyz[frame.rows, 0])

    def _solve(self, frame: VoFrame, prior: np.ndarray | None) -> PoseResult | None:
        use = self._background_points(frame)
        result = solve_pose(self.map.xyz[frame.rows[use]], frame.xy[use], self.camera.K,
                            prior=prior)  # fmt: skip
        if result is None:
            return None
        return PoseResult(T_cw=result.T_cw, inliers=_spread(use, result.inliers),
                          rms_px=result.rms_px)  # fmt: skip

    def _accept(self, frame: VoFrame, result: PoseResult) -> None:
        """``frame`` takes the pose; background points that disagree with it (outliers among
        the points used) lose their point and keep their track. ``result`` may predate the
        features a relocalisation appended to ``frame``: those are left as they are."""
        self._failures = 0
        frame.T_cw = result.T_cw
        frame.epoch = self.epoch
        frame.inliers = int(result.inliers.sum())
        solved = len(result.inliers)
        bad = self._background_points(frame)[:solved] & ~result.inliers
        self.map.xyz[frame.rows[:solved][bad]] = np.nan

    def _refind(self, frame: VoFrame, prior: np.ndarray | None) -> bool:
        """Look again, in ``frame``, for the map points its tracks lost (relocalisation on the
        map's keyframes): the background points of the best-supported posed frame of this map
        that ``frame`` does not track are followed by LK from that frame, each started where
        ``prior`` (the constant-velocity pose) projects it, and resume their tracks where the
        forward-backward check passes. Returns whether any was found."""
        if prior is None:
            return False
        keyframe = self._keyframe(frame.index)
        if keyframe is None:
            return False
        use = self._background_points(keyframe) & ~np.isin(keyframe.uids, frame.uids)
        if use.sum() < MIN_REFIND:
            return False
        xyz = self.map.xyz[keyframe.rows[use]]
        guess, depth = self.camera.project(transform(prior, xyz))
        h, w = frame.gray.shape
        inside = (depth > 0) & np.isfinite(guess).all(1)
        inside &= (guess[:, 0] >= 0) & (guess[:, 0] < w) & (guess[:, 1] >= 0) & (guess[:, 1] < h)
        if inside.sum() < MIN_REFIND:
            return False
        picks = np.nonzero(use)[0][inside]
        moved, ok = track_lk(keyframe.small, frame.small, keyframe.xy[picks], guess[inside])
        if ok.sum() < MIN_REFIND:
            return False
        picks, xy = picks[ok], moved[ok]
        rows, uids = keyframe.rows[picks], keyframe.uids[picks]
        self.map.observe(frame.index, rows, xy)
        self._append(frame, xy, rows, uids)
        return True

    def _keyframe(self, index: int) -> VoFrame | None:
        """The stored frame of this map before ``index`` with the most background points whose
        tracks are still live (a frame with a pose; the most recent among equals)."""
        best, count = None, 0
        for frame in self.frames.values():
            if frame.index >= index or frame.T_cw is None or frame.epoch != self.epoch:
                continue
            n = int(self._background_points(frame).sum())
            if n >= count:
                best, count = frame, n
        return best

    def _bridge(self, frame: VoFrame) -> bool | None:
        """Pose ``frame`` from the two-view geometry of its tracks shared with the last posed
        frame of this map, at the map's scale (from the shared tracks with points, else from
        the camera's last step), when that pair has the parallax an initialisation needs; the
        tracks get 3D points and the frames between are posed on them.

        Returns True when ``frame`` was posed; False when it was not but shares enough tracks
        with that frame for a later one to be (the parallax grows); None when it does not.
        """
        anchor = next((f for f in reversed(self.frames.values()) if f.index < frame.index
                       and f.T_cw is not None and f.epoch == self.epoch), None)  # fmt: skip
        if anchor is None:
            return None
        i0, i1 = self._shared(anchor, frame)
        if len(i0) < self.p.init_min_tracks:
            return None
        labels = self.map.label[frame.rows[i1]]
        picked = self._initial_pair(anchor, frame, i0, i1, (labels == 0) | (labels == UNLABELLED))
        if picked is None or picked[2]:
            return False
        i0, i1 = picked[0], picked[1]
        result = initialise(self.camera.K, anchor.xy[i0], frame.xy[i1])
        if result is None:
            return False
        scale = self._bridge_scale(anchor, frame, i0, result)
        if scale is None:
            return False
        assert anchor.T_cw is not None
        relative = result.T_cw.copy()
        relative[:3, 3] *= scale
        frame.T_cw = relative @ anchor.T_cw
        frame.epoch = self.epoch
        good = np.isfinite(result.xyz[:, 0]) & ~np.isfinite(self.map.xyz[frame.rows[i1], 0])
        world = transform(invert(anchor.T_cw), scale * result.xyz[good])
        self.map.xyz[frame.rows[i1[good]]] = world
        frame.inliers = int(np.isfinite(result.xyz[:, 0]).sum())
        self._pose_between(anchor.index, frame.index)
        return True

    def _bridge_scale(
        self, anchor: VoFrame, frame: VoFrame, i0: np.ndarray, result: TwoViewResult
    ) -> float | None:
        """The factor that brings the two-view ``result`` (unit median depth) to the map's
        scale: the median ratio of the map's depths to its depths in ``anchor`` over the
        shared tracks that have both, else the camera's last step over the frames between."""
        assert anchor.T_cw is not None
        rows = anchor.rows[i0]
        known = self.map.valid(rows, anchor.uids[i0]) & np.isfinite(self.map.xyz[rows, 0])
        known &= np.isfinite(result.xyz[:, 0])
        if known.sum() >= MIN_SCALE_POINTS:
            depth = transform(anchor.T_cw, self.map.xyz[rows[known]])[:, 2]
            ratio = depth / result.xyz[known, 2]
            ratio = ratio[ratio > 0]
            if len(ratio) >= MIN_SCALE_POINTS:
                return float(np.median(ratio))
        posed = [
            f
            for f in reversed(self.frames.values())
            if f.index <= anchor.index and f.T_cw is not None and f.epoch == self.epoch
        ]
        if len(posed) < 2:
            return None
        a, b = posed[0], posed[1]
        assert a.T_cw is not None and b.T_cw is not None
        step = np.linalg.norm(centre(a.T_cw) - centre(b.T_cw)) / (a.index - b.index)
        length = np.linalg.norm(result.T_cw[:3, 3])
        if step <= 0 or length <= 0:
            return None
        return float(step * (frame.index - anchor.index) / length)

    @staticmethod
    def _shared(a: VoFrame, b: VoFrame) -> tuple[np.ndarray, np.ndarray]:
        """Indices into ``a`` and ``b`` of the features on the same tracks."""
        _, i0, i1 = np.intersect1d(a.uids, b.uids, assume_unique=True, return_indices=True)
        return i0.astype(np.int64), i1.astype(np.int64)

    def _try_initialise(self, frame: VoFrame) -> None:
        ref = self.frames.get(self._reference) if self._reference is not None else None
        if ref is None or ref.index == frame.index:
            self._reference = frame.index
            return
        i0, i1 = self._shared(ref, frame)
        if len(i0) < self.p.init_min_tracks:
            self._reference = frame.index  # too few shared tracks: start over from here
            return
        labels = self.map.label[frame.rows[i1]]
        background = (labels == 0) | (labels == UNLABELLED)
        picked = self._initial_pair(ref, frame, i0, i1, background)
        if picked is None:
            return
        use0, use1, planar = picked
        uv0, uv1 = ref.xy[use0], frame.xy[use1]
        result = (
            initialise_planar(self.camera.K, uv0, uv1, ref.xy[i0], frame.xy[i1]) if planar
            else initialise(self.camera.K, uv0, uv1)
        )  # fmt: skip
        i0, i1 = use0, use1
        if result is None:
            return
        ref.T_cw = np.eye(4)
        frame.T_cw = result.T_cw
        ref.epoch = frame.epoch = self.epoch
        good = np.isfinite(result.xyz[:, 0])
        self.map.xyz[frame.rows[i1[good]]] = result.xyz[good]
        frame.inliers = int(good.sum())
        self.initialised = True
        self._failures = 0
        self._pose_between(ref.index, frame.index)

    def _initial_pair(
        self, ref: VoFrame, frame: VoFrame, i0: np.ndarray, i1: np.ndarray,
        background: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, bool] | None:  # fmt: skip
        """The shared tracks (indices into ``ref`` and ``frame``) to start the map from and
        whether they lie on one plane, or None while the pair has too little parallax.

        Background tracks (paper III-A). With ``init_all_tracks``, when they alone show no
        parallax beyond a homography (a far background while the camera turns) but all tracks
        do (the parallax is on nearer objects), all of them, counting on the essential-matrix
        RANSAC to take moving objects' tracks for outliers. Off by default: on DAVIS "dog" the
        parallax of the running dog started a wrong map (mean IoU 0.83 -> 0.74).
        """
        choices = [background, np.ones_like(background)] if self.p.init_all_tracks else [background]
        for use in choices:
            uv0, uv1 = ref.xy[i0[use]], frame.xy[i1[use]]
            if len(uv0) < self.p.init_min_tracks:
                continue
            if np.median(np.linalg.norm(uv1 - uv0, axis=1)) < self.p.init_parallax_px:
                return None
            # Under the threshold a homography explains the motion: a rotation (E would confuse
            # rotation and translation) or a planar background (E is not unique), which the
            # homography's decomposition starts from when it has parallax.
            if homography_residual(uv0, uv1) >= self.p.init_residual_px:
                return i0[use], i1[use], False
            if self.p.init_planar or len(i0) < self.p.init_planar_below:
                return i0[use], i1[use], True
        return None

    def _pose_between(self, first: int, last: int) -> None:
        """Poses, by PnP on the new map, of the stored frames strictly between ``first`` and
        ``last`` (the frames the initialiser waited through), so an edge result on one of
        them can be carried through 3D too."""
        for index, frame in self.frames.items():
            if not first < index < last or frame.T_cw is not None:
                continue
            valid = self.map.valid(frame.rows, frame.uids)
            xyz = self.map.xyz[frame.rows]
            labels = self.map.label[frame.rows]
            use = valid & np.isfinite(xyz[:, 0]) & ((labels == 0) | (labels == UNLABELLED))
            result = solve_pose(xyz[use], frame.xy[use], self.camera.K)
            if result is not None:
                frame.T_cw, frame.epoch = result.T_cw, self.epoch
                frame.inliers = int(result.inliers.sum())

    def _triangulate_new(self, frame: VoFrame) -> None:
        """3D points for tracks of ``frame`` without one, from their first observation."""
        rows = frame.rows
        need = ~np.isfinite(self.map.xyz[rows, 0])
        first = self.map.first_frame[rows]
        need &= frame.index - first >= 1
        if not need.any():
            return
        for first_index in np.unique(first[need]):
            source = self.frames.get(int(first_index))
            if source is None or source.T_cw is None or source.epoch != frame.epoch:
                continue
            pick = np.nonzero(need & (first == first_index))[0]
            xyz = triangulate(
                self.camera.K, source.T_cw, frame.T_cw, self.map.first_xy[rows[pick]],
                frame.xy[pick], min_angle_deg=self.p.triangulate_min_angle_deg,
            )  # fmt: skip
            good = np.isfinite(xyz[:, 0])
            self.map.xyz[rows[pick[good]]] = xyz[good]

    # -- bookkeeping --------------------------------------------------------------------------

    def _constant_velocity(self, index: int) -> np.ndarray | None:
        posed = [
            f for f in reversed(self.frames.values()) if f.T_cw is not None and f.index < index
        ]
        if not posed:
            return None
        if len(posed) == 1:
            return posed[0].T_cw
        a, b = posed[0], posed[1]
        step = a.T_cw @ np.linalg.inv(b.T_cw)
        steps = (index - a.index) / max(1, a.index - b.index)
        return step @ a.T_cw if abs(steps - 1.0) < 1e-9 else a.T_cw

    def _remember(self, frame: VoFrame) -> None:
        self.frames[frame.index] = frame
        oldest = frame.index - self.p.history
        for index in list(self.frames):
            if index > oldest:
                break  # ordered by index
            if index not in self.pinned and index != self._reference:
                del self.frames[index]

    def depth_of(self, frame: VoFrame, picks: np.ndarray) -> np.ndarray:
        """(len(picks),) depth in ``frame``'s camera of its features ``picks`` (nan: no point)."""
        xyz = self.map.xyz[frame.rows[picks]]
        valid = self.map.valid(frame.rows[picks], frame.uids[picks])
        xyz[~valid] = np.nan
        assert frame.T_cw is not None
        return transform(frame.T_cw, xyz)[:, 2]
