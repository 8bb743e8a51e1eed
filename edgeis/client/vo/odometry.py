"""The per-frame VO loop (III-B): features, tracks, camera pose, new points, a bounded map.

Each frame: the previous frame's features are followed by LK (``features.track_lk``),
extending their tracks, and new corners (found at half resolution) fill the places without
one; the camera pose is solved by PnP RANSAC on the background tracks that have 3D points and
refined (``pose``); tracks seen from two poses with enough parallax get 3D points (monocular
scale follows from the initial pair); stale tracks are culled. Before the map exists (or after
tracking is lost) the initialiser waits for a frame with enough parallax to a reference frame
(parallax a homography cannot explain: a pure rotation gives no depth and lets the essential
matrix confuse rotation with translation; or, when a homography explains it, a planar
background seen from two places), starts the map from that pair (``initializer``) and poses the
frames it waited through.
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
from edgeis.client.vo.initializer import initialise, initialise_planar, triangulate
from edgeis.client.vo.map import UNLABELLED, TrackMap
from edgeis.client.vo.pinhole import PinholeCamera, transform
from edgeis.client.vo.pose import solve_pose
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
    init_min_tracks: int = setting(
        80, min=5, help="tracks shared with the reference frame needed to try"
    )
    lost_after: int = setting(3, min=1, help="failed frames before the map is dropped")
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
            moved, ok = track_lk(prev.small, small, prev.xy[keep])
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
        xyz = self.map.xyz[frame.rows]
        labels = self.map.label[frame.rows]
        use = np.isfinite(xyz[:, 0]) & ((labels == 0) | (labels == UNLABELLED))
        prior = self._constant_velocity(frame.index)
        result = solve_pose(xyz[use], frame.xy[use], self.camera.K, prior=prior)
        if result is None:
            self._failures += 1
            if self._failures >= self.p.lost_after:
                self.initialised = False
                self.map.reset_points()
                self.epoch += 1
                self._reference = frame.index
            return
        self._failures = 0
        frame.T_cw = result.T_cw
        frame.epoch = self.epoch
        frame.inliers = int(result.inliers.sum())
        bad = np.nonzero(use)[0][~result.inliers]
        self.map.xyz[frame.rows[bad]] = np.nan  # outliers lose their point, keep their track

    def _try_initialise(self, frame: VoFrame) -> None:
        ref = self.frames.get(self._reference) if self._reference is not None else None
        if ref is None or ref.index == frame.index:
            self._reference = frame.index
            return
        ref_pos = {int(u): i for i, u in enumerate(ref.uids)}
        pairs = [(ref_pos[int(u)], j) for j, u in enumerate(frame.uids) if int(u) in ref_pos]
        if len(pairs) < self.p.init_min_tracks:
            self._reference = frame.index  # too few shared tracks: start over from here
            return
        i0, i1 = (np.array(x, np.int64) for x in zip(*pairs, strict=True))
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
            if self.p.init_planar:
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
        need &= frame.index - first >= 2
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
