"""``edgeis``: the motion-aware mask transfer as a ``MaskTracker``.

Every frame goes through the VO (``tracking``). An edge result for frame k (possibly older than
the newest frame) labels frame k's tracks with the instances of its masks, and each object keeps
frame k as its source. On every frame each object's mask is carried:

* ``vo``: camera localised in both frames, >= 3 in-mask points with depth, and the object's
  points reproject where they are seen now (it is static): the source contour projected
  through 3D (``mask_prediction``) by the camera's motion, extended beyond the image border
  where the source mask touched it;
* ``vo-object``: the points do not follow the camera's motion but >= 8 of them fit one rigid
  motion of their own (PnP on the object's points, paper Eq. 6): the contour projected by it;
* otherwise a homography of the object's own tracked features when 90 % of those well inside
  it fit one within 1 px (a rigid object moving, or a far one: ``homography``);
* otherwise (a deforming object, too few features, the camera not localised) the
  mask shown on the previous frame is carried by dense DIS flow computed around that object
  only (``flow``: per-pixel motion follows deformation; its cost grows with the object, not the
  image), its pixels near the contour then decided by the object's colours in the edge result
  against those of the background around it (``appearance``); without dense flow, a homography
  of the object's own tracked features, else their median ``shift``, else ``hold``
  (``fallback``).

Objects are drawn far to near so a nearer one hides a farther one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import cv2
import numpy as np

from edgeis.camera import CameraIntrinsics
from edgeis.client.flow_warp import RoiFlowWarp, to_gray
from edgeis.client.interfaces import TrackedMask, TrackerSignals
from edgeis.client.transfer.appearance import ColourModel
from edgeis.client.transfer.labels import (
    CONTOUR_BAND_PX,
    core_mask,
    label_points,
    padded_box,
    pixel_indices,
    touches_border,
)
from edgeis.client.transfer.mask_prediction import SourceContours, project_contours, source_contours
from edgeis.client.transfer.sparse import (
    MIN_HOMOGRAPHY_MATCHES,
    fit_homography,
    transfer_2d,
    warp_mask,
)
from edgeis.client.vo.features import FastCornerDetector, FeatureParams
from edgeis.client.vo.frame import VoFrame
from edgeis.client.vo.odometry import TrackingParams, VisualOdometry
from edgeis.client.vo.pinhole import PinholeCamera, invert, transform
from edgeis.client.vo.pose import reprojection_errors, solve_pose

MIN_OBJECT_POINTS = 3  # paper III-B: fewer points than this cannot give an object's pose
MIN_OBJECT_PNP_POINTS = 8  # a moving object's own PnP needs this many points to be trusted
OBJECT_PNP_ITERATIONS = 30  # >= 90 % inliers wanted: 30 samples of 4 find them (odds 0.9999)
STATIC_REPROJECTION_PX = 3.0  # median error above which an object is taken to move
DEPTH_OUTLIER_LOG = 0.25  # |log(depth / neighbours' median)| beyond which a depth is not used
DEPTH_NEIGHBOURS = 5
CORE_SHARE = 0.3  # depth from the points well inside the mask when they are this share
OBJECT_FEATURES = 60  # extra corners started inside each edge mask
OBJECT_FEATURE_SPACING_PX = 5
VO_CONFIDENT_POINTS = 12  # in-mask points with depth at which a 3D transfer is fully trusted
NEW_CONTENT_RADIUS_PX = 16  # a new feature this close to a labelled one is not new content
BORDER_EXTENSION_PX = 160  # a mask cut by the image border is taken to go on this far
# This share of an object's inner tracks fitting one homography within RIGID_PX: it moves
# rigidly (looser, and the bodies of deforming animals pass while their legs do not follow).
RIGID_INLIER_SHARE = 0.9
RIGID_PX = 1.0
FLOW_REACH_FRAMES = 4.0  # the flow box spans this many frames of the object's motion ...
FLOW_MIN_MARGIN_PX = 32  # ... beyond this margin
GAP_ALIGN_PX = 3.0  # RANSAC threshold of the similarity that pre-aligns flow across a gap
# Object corners are looked for in the object's box grown by this (>= the LK border margin plus
# FAST's radius, so the corners are those a whole-image search finds).
OBJECT_CROP_PAD_PX = 8


@dataclass(frozen=True)
class ObjectConfidence:
    """Support of one object's transfer: points with depth, median reprojection error (px) of
    its points seen now (nan when none), the method used."""

    points: int
    reprojection_px: float
    method: str


@dataclass
class ShownMask:
    """The mask an object was shown with: frame index and (H, W) bool mask, or float32 soft mask
    (>= 0.5 is inside) where flow produced it; the flow path carries it on from there."""

    frame: int
    soft: np.ndarray


class VoMaskTracker:
    """Carries edge masks to every frame by visual odometry, with a 2D fallback per object."""

    name = "edgeis"

    def __init__(
        self,
        intrinsics: CameraIntrinsics,
        params: TrackingParams | None = None,
        *,
        flow_fallback: bool = True,
        transfer_3d: bool = True,
        appearance: bool = True,
        forward_backward: bool = True,
    ) -> None:
        """``flow_fallback``: objects the VO cannot carry take dense flow around them (else the
        sparse 2D fallback of ``fallback``). ``transfer_3d``: carry objects through 3D where the
        VO can (else every object goes the 2D way: homography, then flow; the VO still runs for
        the tracks and the offload-policy signals). ``appearance``: a flow-carried mask is refined
        near its contour by the object's colour model (``appearance``; colour images only).
        ``forward_backward``: that refinement trusts the flow less where its forward-backward
        check fails (a second flow call per object)."""
        self.camera = PinholeCamera(intrinsics)
        self.vo = VisualOdometry(self.camera, params)
        self._sources: list[TrackedMask] = []
        self._order: list[int] = []  # indices of the sources, smallest mask first
        self._source_index = -1
        self._shown: dict[int, ShownMask] = {}
        self._cores: dict[int, np.ndarray] = {}
        self._contour_cache: dict[int, SourceContours | None] = {}
        self._not_rigid: set[int] = set()  # objects whose own PnP failed since the edge result
        self._not_planar: set[int] = set()  # objects no homography fitted since the result
        self.confidence: dict[int, ObjectConfidence] = {}
        self._flow = RoiFlowWarp() if flow_fallback else None
        self._transfer_3d = transfer_3d
        self._appearance = appearance
        self._forward_backward = forward_backward
        self._colours: dict[int, ColourModel | None] = {}
        if not transfer_3d:
            self.name = "edgeis-2d"
        self._object_detector = FastCornerDetector(
            FeatureParams(target=OBJECT_FEATURES, grid=(4, 4), fast_threshold=5)
        )

    def update(self, frame_index: int, image: np.ndarray, masks: Sequence[TrackedMask]) -> None:
        if frame_index < self._source_index:
            return
        frame = self._frame(frame_index, image)
        self._source_index = frame_index
        self._sources = [m for m in masks if m.mask.any()]
        # Smallest first: a frame's half-resolution flow budget goes to the objects whose
        # masks a quarter-resolution flow would blur most.
        areas = [int(m.mask.sum()) for m in self._sources]
        self._order = sorted(range(len(areas)), key=areas.__getitem__)
        self._shown = {m.instance_id: ShownMask(frame_index, m.mask) for m in self._sources}
        self._cores = {m.instance_id: core_mask(m.mask) for m in self._sources}
        colour = self._appearance and image.ndim == 3
        self._colours = {
            m.instance_id: ColourModel.learn(image, m.mask) if colour else None
            for m in self._sources
        }
        self._contour_cache = {}
        self._not_rigid = set()
        self._not_planar = set()
        self.vo.pinned = {frame_index} if frame is not None else set()
        if frame is not None:
            self._add_object_features(frame)
            self._label(frame, label_points(self._sources, frame.xy))

    def predict(self, frame_index: int, image: np.ndarray) -> list[TrackedMask]:
        frame = self._frame(frame_index, image)
        source = self.vo.frames.get(self._source_index)
        results: dict[int, tuple[float, TrackedMask]] = {}
        self.confidence = {}
        with self.vo.clock.stage("objects"):
            matched = self._matched_features(source, frame)
        if self._flow is not None:
            self._flow.new_frame()
        for position in self._order:
            obj = self._sources[position]
            if frame is None or source is None:
                mask, method, depth = obj.mask, "hold", np.inf
                conf = ObjectConfidence(0, np.nan, "hold")
            elif source.index == frame.index:
                mask, method, depth = obj.mask, obj.method, np.inf
                conf = ObjectConfidence(0, 0.0, "edge")
            else:
                assert matched is not None
                mask, method, depth, conf = self._transfer(obj, source, frame, matched, image)
            self.confidence[obj.instance_id] = conf
            results[position] = (depth, replace(obj, mask=mask, method=method))
        out = [results[i] for i in range(len(self._sources))]
        with self.vo.clock.stage("masks"):
            masks = self._occlude(out)
            if frame is not None:
                for m in masks:
                    shown = self._shown.get(m.instance_id)
                    if shown is None or shown.frame < frame.index or m.method != "flow":
                        self._shown[m.instance_id] = ShownMask(frame.index, m.mask)
            if frame is not None and frame.index != self._source_index and masks:
                fresh = self.vo.map.first_frame[frame.rows] == frame.index
                if fresh.any():
                    self._label(frame, label_points(masks, frame.xy[fresh]), only=fresh)
        return [m for m in masks if m.mask.any()]

    def signals(self) -> TrackerSignals:
        """Offload-policy signals of the last predicted frame (``edgeis.client.keyframes``).

        New content: live features whose track started after the last edge frame and that lie
        more than NEW_CONTENT_RADIUS_PX from every live track the edge frame labelled (the VO
        keeps topping up its features, and a new corner between labelled ones is not new
        content); before any edge result every feature is new. Static: objects carried through
        3D ("vo"); their confidence is their points with depth over VO_CONFIDENT_POINTS (at
        most 1). Objects carried in 2D get no confidence here (the policy rates them by method).
        """
        has_result = self._source_index >= 0
        frame = self.vo.last
        if frame is None or len(frame.rows) == 0:
            return TrackerSignals(
                has_edge_result=has_result, new_content_share=float(not has_result)
            )
        valid = self.vo.map.valid(frame.rows, frame.uids)
        new = valid.copy()
        if has_result:
            labelled = valid & (self.vo.map.first_frame[frame.rows] <= self._source_index)
            new &= ~labelled
            new[new] = self._far_from(frame, labelled, new)
        vo = {k: c for k, c in self.confidence.items() if c.method == "vo"}
        return TrackerSignals(
            has_edge_result=has_result,
            new_content_share=float(new.sum()) / max(1, int(valid.sum())),
            new_content_xy=frame.xy[new].astype(np.float32).reshape(-1, 2),
            static_ids=frozenset(vo),
            confidence={k: min(1.0, c.points / VO_CONFIDENT_POINTS) for k, c in vo.items()},
        )

    @staticmethod
    def _far_from(frame: VoFrame, anchors: np.ndarray, picks: np.ndarray) -> np.ndarray:
        """(picks.sum(),) bool: features ``picks`` farther than NEW_CONTENT_RADIUS_PX from every
        feature ``anchors`` (both (N,) bool over the frame's features)."""
        if not anchors.any():
            return np.ones(int(picks.sum()), bool)
        h, w = frame.gray.shape
        free = np.full((h, w), 255, np.uint8)
        px = pixel_indices(frame.xy[anchors], (h, w))
        free[px[:, 1], px[:, 0]] = 0
        distance = cv2.distanceTransform(free, cv2.DIST_L2, 3)
        at = pixel_indices(frame.xy[picks], (h, w))
        return distance[at[:, 1], at[:, 0]] > NEW_CONTENT_RADIUS_PX

    # -- internals ----------------------------------------------------------------------------

    def _frame(self, frame_index: int, image: np.ndarray) -> VoFrame | None:
        frame = self.vo.frames.get(frame_index)
        if frame is None and (self.vo.last is None or frame_index > self.vo.last.index):
            frame = self.vo.process(frame_index, to_gray(image))
        return frame

    def _add_object_features(self, frame: VoFrame) -> None:
        """Mask-aware selection (III-A): extra corners inside each object, as the sparse
        background grid leaves small objects with too few features to carry their masks.
        Each object's corners are looked for in its box only (a whole-image FAST pass per
        object cost 5 ms each), and all of them are carried through the frames after a late
        result's together."""
        kernel = np.ones((2 * CONTOUR_BAND_PX + 1,) * 2, np.uint8)
        h, w = frame.gray.shape
        taken = np.zeros((h, w), np.uint8)
        px = pixel_indices(frame.xy, (h, w))
        taken[px[:, 1], px[:, 0]] = 255
        spacing = np.ones((2 * OBJECT_FEATURE_SPACING_PX + 1,) * 2, np.uint8)
        taken = cv2.dilate(taken, spacing)
        found = []
        for obj in self._sources:
            box = padded_box(obj.mask, OBJECT_CROP_PAD_PX)
            if box is None:
                continue
            x0, y0, x1, y1 = box
            allowed = cv2.erode(obj.mask[y0:y1, x0:x1].astype(np.uint8), kernel) * 255
            allowed[taken[y0:y1, x0:x1] > 0] = 0
            found.append(self._object_detector.detect(frame.gray, allowed, OBJECT_FEATURES, box))
        if found:  # one LK pass per later frame for all objects' corners (a late result)
            self.vo.add_features(frame.index, np.concatenate(found))

    def _label(self, frame: VoFrame, labels: np.ndarray, only: np.ndarray | None = None) -> None:
        """Set the map labels of ``frame``'s features: (N,) ``labels`` of all of them, or of
        those ``only`` (an (N,) bool) picks."""
        picks = np.arange(len(frame.rows)) if only is None else np.nonzero(only)[0]
        valid = self.vo.map.valid(frame.rows[picks], frame.uids[picks])
        self.vo.map.label[frame.rows[picks[valid]]] = labels[valid]

    @staticmethod
    def _matched_features(
        source: VoFrame | None, frame: VoFrame | None
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """Indices (into source, into frame) of the features both frames share (same track)."""
        if source is None or frame is None:
            return None
        _, src_i, dst_i = np.intersect1d(source.uids, frame.uids, return_indices=True)
        return src_i, dst_i

    def _contours(self, obj: TrackedMask) -> SourceContours | None:
        """The source object's contours (traced once per edge result), extended beyond the
        image border where the mask touches it."""
        if obj.instance_id not in self._contour_cache:
            border = BORDER_EXTENSION_PX if touches_border(obj.mask) else 0
            self._contour_cache[obj.instance_id] = source_contours(obj.mask, border)
        return self._contour_cache[obj.instance_id]

    def _core(self, obj: TrackedMask) -> np.ndarray:
        """``core_mask`` of a source object (computed once per edge result)."""
        core = self._cores.get(obj.instance_id)
        if core is None:
            core = self._cores[obj.instance_id] = core_mask(obj.mask)
        return core

    def _object_depths(self, obj: TrackedMask, source: VoFrame) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (K, 2) and depths (K,) in the source camera of the object's features that
        carry its depth: those with a 3D point well inside the mask (an LK window at the
        contour follows the occluding edge, and its point lands at the wrong depth), all
        in-mask ones when too few are (under CORE_SHARE of them); depths far from those of
        their neighbours are dropped."""
        px = pixel_indices(source.xy, obj.mask.shape)
        inside = np.nonzero(obj.mask[px[:, 1], px[:, 0]])[0]
        if not len(inside):
            return np.zeros((0, 2)), np.zeros(0)
        depth = self.vo.depth_of(source, inside)
        has = np.isfinite(depth) & (depth > 0)
        core = has & (self._core(obj)[px[inside, 1], px[inside, 0]] > 0)
        # A thin object has few points that deep inside; bunched, they cannot give a long or
        # slanted object its depth along it, so then all in-mask points are used.
        enough = max(MIN_OBJECT_POINTS, CORE_SHARE * has.sum())
        use = core if core.sum() >= enough else has
        xy, z = source.xy[inside[use]].astype(np.float64), depth[use]
        if len(z) > DEPTH_NEIGHBOURS:
            # A point far from the depth of its image neighbours is an outlier (a slanted or
            # long object changes depth smoothly along it, so no global median is used).
            sq = (xy * xy).sum(1)
            d2 = sq[:, None] + sq[None, :] - 2.0 * (xy @ xy.T)
            np.fill_diagonal(d2, np.inf)
            nearest = np.argpartition(d2, DEPTH_NEIGHBOURS - 1, axis=1)[:, :DEPTH_NEIGHBOURS]
            local = np.median(z[nearest], axis=1)
            agree = np.abs(np.log(z / local)) <= DEPTH_OUTLIER_LOG
            if agree.sum() >= MIN_OBJECT_POINTS:
                xy, z = xy[agree], z[agree]
        return xy, z

    def _object_motion(
        self, instance_id: int, source: VoFrame, frame: VoFrame, src_i: np.ndarray,
        dst_i: np.ndarray,
    ) -> tuple[np.ndarray, float, int] | None:  # fmt: skip
        """The object's own rigid motion from the source camera to ``frame``'s (paper Eq. 6):
        PnP on its points (source-camera coordinates) and where they are tracked now.

        Returns (4, 4) source camera -> current camera for the object, the RMS reprojection
        error (px) and the inliers; None when the camera's motion already explains the
        points (a static object: median error <= STATIC_REPROJECTION_PX; also when there are
        too few points to tell). A moving object without a consistent fit returns a zero
        support (its points are no rigid body seen from here: the 2D transfer takes it); its
        PnP is not tried again until the next edge result (points triangulated while it moved
        do not become consistent later, and the PnP is the costliest step of a frame).
        """
        assert source.T_cw is not None and frame.T_cw is not None
        xyz = self.vo.map.xyz[source.rows[src_i]]
        valid = self.vo.map.valid(source.rows[src_i], source.uids[src_i]) & np.isfinite(xyz[:, 0])
        if valid.sum() < MIN_OBJECT_POINTS:
            return None
        camera_motion = frame.T_cw @ invert(source.T_cw)
        points = transform(source.T_cw, xyz[valid])
        uv = frame.xy[dst_i[valid]]
        errors = reprojection_errors(camera_motion, self.camera.K, points, uv)
        if np.median(errors) <= STATIC_REPROJECTION_PX:
            return None
        if valid.sum() >= MIN_OBJECT_PNP_POINTS and instance_id not in self._not_rigid:
            result = solve_pose(
                points, uv, self.camera.K, prior=camera_motion, threshold_px=RIGID_PX,
                min_inliers=MIN_OBJECT_PNP_POINTS, iterations=OBJECT_PNP_ITERATIONS,
            )  # fmt: skip
            if result is not None and result.inliers.mean() >= RIGID_INLIER_SHARE:
                return result.T_cw, result.rms_px, int(result.inliers.sum())
            self._not_rigid.add(instance_id)
        return camera_motion, float(np.median(errors)), 0

    def _transfer(
        self, obj: TrackedMask, source: VoFrame, frame: VoFrame,
        matched: tuple[np.ndarray, np.ndarray], image: np.ndarray,
    ) -> tuple[np.ndarray, str, float, ObjectConfidence]:  # fmt: skip
        """The object's mask on ``frame`` (whose (H, W, 3) uint8 BGR or (H, W) grey image is
        ``image``), its method, depth (inf: unknown) and support."""
        clock = self.vo.clock
        with clock.stage("objects"):
            src_all, dst_all = matched
            px = pixel_indices(source.xy[src_all], obj.mask.shape)
            pick = obj.mask[px[:, 1], px[:, 0]]
            src_i, dst_i = src_all[pick], dst_all[pick]
            core = self._core(obj)[px[pick, 1], px[pick, 0]] > 0
            # Tracks at the contour may follow the background or the occluding edge: the 2D
            # fits use the ones well inside when there are enough.
            fit_src, fit_dst = (src_i[core], dst_i[core]) if core.sum() >= 8 else (src_i, dst_i)
            plan = self._plan_3d(obj, source, frame, src_i, dst_i)
        error = plan[1] if plan is not None else np.nan
        if plan is not None and plan[0] is not None:
            to_frame, _, static, xy, z = plan
            with clock.stage("masks"):
                contours = self._contours(obj)
                projected = (
                    None if contours is None
                    else project_contours(contours, to_frame, xy, z, self.camera)
                )  # fmt: skip
            if projected is not None:
                method = "vo" if static else "vo-object"
                conf = ObjectConfidence(len(z), error, method)
                return projected.mask, method, projected.depth, conf
        with clock.stage("objects"):
            # An object no homography fitted keeps failing until the next edge result: its
            # tracks only get fewer, and a deformation away from the result only grows.
            rigid = None if obj.instance_id in self._not_planar else fit_homography(
                source.xy[fit_src].reshape(-1, 2), frame.xy[fit_dst].reshape(-1, 2),
                share=RIGID_INLIER_SHARE, threshold_px=RIGID_PX,
            )  # fmt: skip
            if rigid is None:
                self._not_planar.add(obj.instance_id)
        with clock.stage("masks"):
            if rigid is not None:
                conf = ObjectConfidence(len(src_i), error, "homography")
                return warp_mask(obj.mask, rigid), "homography", np.inf, conf
            shown = self._shown.get(obj.instance_id)
            previous = self.vo.frames.get(shown.frame) if shown is not None else None
            same_size = previous is not None and previous.gray.shape == frame.gray.shape
            if self._flow is not None and shown is not None and previous is not None and same_size:
                # The flow box reaches as far as the object's tracks move in a few frames.
                speed = np.linalg.norm(self.vo.map.velocity[frame.rows[dst_i]], axis=1)
                reach = FLOW_REACH_FRAMES * float(np.median(speed)) if len(speed) else np.inf
                margin = None if not np.isfinite(reach) else int(FLOW_MIN_MARGIN_PX + reach)
                prev_gray, prev_soft = self._align_across_gap(previous, frame, shown.soft, margin)
                colour = self._colours.get(obj.instance_id)
                if colour is None or image.ndim != 3:
                    soft = self._flow.warp(prev_gray, frame.gray, prev_soft, margin)
                elif self._forward_backward:
                    soft, error = self._flow.warp_checked(prev_gray, frame.gray, prev_soft, margin)
                    soft = colour.refine(image, soft, error)
                else:
                    soft = self._flow.warp(prev_gray, frame.gray, prev_soft, margin)
                    soft = colour.refine(image, soft)
                self._shown[obj.instance_id] = ShownMask(frame.index, soft)
                conf = ObjectConfidence(len(src_i), error, "flow")
                return soft >= 0.5, "flow", np.inf, conf
            mask, method = transfer_2d(
                obj.mask, source.xy[fit_src].reshape(-1, 2), frame.xy[fit_dst].reshape(-1, 2)
            )
        return mask, method, np.inf, ObjectConfidence(len(src_i), error, method)

    def _align_across_gap(
        self, previous: VoFrame, frame: VoFrame, soft: np.ndarray, margin: int | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """``previous``'s (H, W) uint8 grey image and the (H, W) soft (float32) or bool mask on it,
        pre-aligned to ``frame`` when frames lie between them (an edge result that arrived late,
        or frames the device skipped; the mask is then float32): dense flow only follows a few
        frames of motion, so the tracks the two frames share inside the mask give a similarity
        first (RANSAC, GAP_ALIGN_PX) and the flow refines what is left. With fewer than
        MIN_HOMOGRAPHY_MATCHES shared tracks inside the mask the mask is flowed through the
        stored frames between instead (``_flow_through_gap``; ``margin``: the flow's, px).
        Unchanged on consecutive frames."""
        if frame.index - previous.index <= 1:
            return previous.gray, soft
        shared = self._matched_features(previous, frame)
        assert shared is not None
        a, b = shared
        px = pixel_indices(previous.xy[a], soft.shape)
        inside = soft[px[:, 1], px[:, 0]] >= 0.5
        if inside.sum() < MIN_HOMOGRAPHY_MATCHES:
            return self._flow_through_gap(previous, frame, soft, margin)
        A, _ = cv2.estimateAffinePartial2D(
            previous.xy[a][inside].astype(np.float32), frame.xy[b][inside].astype(np.float32),
            method=cv2.RANSAC, ransacReprojThreshold=GAP_ALIGN_PX,
        )  # fmt: skip
        if A is None:
            return previous.gray, soft
        size = (soft.shape[1], soft.shape[0])
        gray = cv2.warpAffine(previous.gray, A, size, borderMode=cv2.BORDER_REPLICATE)
        moved = cv2.warpAffine(soft.astype(np.float32), A, size, borderMode=cv2.BORDER_REPLICATE)
        return gray, moved

    def _flow_through_gap(
        self, previous: VoFrame, frame: VoFrame, soft: np.ndarray, margin: int | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """``soft`` on ``previous`` carried by flow through the stored frames between it and
        ``frame``: the grey image of the last frame stepped to and the mask on it. An object
        with too few tracks to align it across the gap moves little from one frame to the
        next, where its small flow box still holds it."""
        assert self._flow is not None
        gray = previous.gray
        between = [f for i, f in self.vo.frames.items() if previous.index < i < frame.index]
        for step in between:
            if step.gray.shape != gray.shape:
                continue
            soft = self._flow.warp(gray, step.gray, soft, margin)
            gray = step.gray
        return gray, soft

    def _plan_3d(
        self, obj: TrackedMask, source: VoFrame, frame: VoFrame, src_i: np.ndarray,
        dst_i: np.ndarray,
    ) -> tuple[np.ndarray | None, float, bool, np.ndarray, np.ndarray] | None:  # fmt: skip
        """How to carry the object through 3D: (4, 4) source camera -> current camera motion
        to project it by (None: it cannot be), the reprojection error (px, nan: unknown),
        whether it is static, and the (K, 2) pixels and (K,) depths of its depth features.
        None when the two frames are not both localised in one map."""
        posed = source.T_cw is not None and frame.T_cw is not None and source.epoch == frame.epoch
        if not posed or not self._transfer_3d:
            return None
        assert source.T_cw is not None and frame.T_cw is not None
        moved = self._object_motion(obj.instance_id, source, frame, src_i, dst_i)
        static = moved is None
        if moved is not None:
            to_frame, error, support = moved
        else:
            to_frame, error, support = frame.T_cw @ invert(source.T_cw), np.nan, 0
        xy, z = self._object_depths(obj, source)
        usable = len(z) >= MIN_OBJECT_POINTS and (support > 0 or static)
        return (to_frame if usable else None), error, static, xy, z

    @staticmethod
    def _occlude(items: list[tuple[float, TrackedMask]]) -> list[TrackedMask]:
        """Masks with nearer objects (smaller depth) cut out of farther ones; input order kept."""
        order = sorted(range(len(items)), key=lambda i: items[i][0])
        taken = None
        result: dict[int, TrackedMask] = {}
        for i in order:
            depth, m = items[i]
            mask = m.mask
            if np.isfinite(depth):
                if taken is not None:
                    mask = mask & ~taken
                taken = mask.copy() if taken is None else taken | mask
            result[i] = replace(m, mask=mask) if mask is not m.mask else m
        return [result[i] for i in range(len(items))]
