"""``edgeis``: the motion-aware mask transfer as a ``MaskTracker``.

Every frame goes through the VO (``edgeis.client.vo.odometry``). An edge result for frame k
(possibly older than the newest frame) labels frame k's tracks with the instances of its masks,
and each object keeps frame k as its source. On every frame each object's mask is carried by
the first of these strategies that can carry it:

* ``vo`` / ``vo-object`` (``rigid``): the source contour projected through 3D by the camera's
  motion (a static object) or by the object's own rigid motion (paper Eq. 6);
* ``homography`` (``homography``): a homography of the object's own tracked features when 90 %
  of those well inside it fit one within 1 px (a rigid object moving, or a far one);
* ``flow`` (``flow``): the mask shown on the previous frame carried by dense DIS flow around the
  object, refined near its contour by the object's colours and snapped to the image's edges
  (a deforming object, too few features, the camera not localised);
* the sparse fallback (``sparse``): a loose homography of the object's tracks, else their
  median ``shift``, else ``hold``.

Objects are drawn far to near so a nearer one hides a farther one. Where two masks whose depth
order is unknown overlap (objects carried in 2D have no depth), the overlap goes to the object
whose own tracks lie there: the tracks of an object moving behind another are lost or hidden,
those of the one in front are carried into the overlap with it. Where the tracks there decide
nothing, it goes to the object whose colour model takes the overlap's pixels for its own: they
show the object in front.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import replace

import cv2
import numpy as np

from edgeis.camera import CameraIntrinsics
from edgeis.client.flow_warp import RoiFlowWarp, to_gray
from edgeis.client.interfaces import TrackedMask, TrackerSignals, TransferMethod
from edgeis.client.transfer.appearance import ColourModel, colour_index
from edgeis.client.transfer.flow import FlowTransfer, shared_tracks
from edgeis.client.transfer.homography import HomographyTransfer
from edgeis.client.transfer.labels import (
    CONTOUR_BAND_PX,
    core_mask,
    label_points,
    padded_box,
    pixel_indices,
)
from edgeis.client.transfer.rigid import RigidTransfer
from edgeis.client.transfer.sparse import SparseTransfer
from edgeis.client.transfer.strategy import (
    Carried,
    ObjectSupport,
    ObjectView,
    ShownMask,
    StageObserver,
    Strategy,
)
from edgeis.client.vo.features import FastCornerDetector, FeatureParams
from edgeis.client.vo.frame import VoFrame
from edgeis.client.vo.odometry import TrackingParams, VisualOdometry
from edgeis.client.vo.pinhole import PinholeCamera

OBJECT_FEATURES = 60  # extra corners started inside each edge mask
OBJECT_FEATURE_SPACING_PX = 5
VO_CONFIDENT_POINTS = 12  # in-mask points with depth at which a 3D transfer is fully trusted
NEW_CONTENT_RADIUS_PX = 16  # a new feature this close to a labelled one is not new content
CORE_TRACKS = 8  # the 2D fits use the tracks well inside the mask when there are this many
# An overlap of two masks of unknown depth order goes to one object when at least this many
# tracks it was labelled with lie in the overlap, OVERLAP_TRACK_RATIO times the other's.
OVERLAP_MIN_TRACKS = 3
OVERLAP_TRACK_RATIO = 3.0
# Without that evidence, to the object whose colour model gives the overlap's pixels a mean
# probability of being its own this much higher than the other's.
OVERLAP_COLOUR_MARGIN = 0.3
# Object corners are looked for in the object's box grown by this (>= the LK border margin plus
# FAST's radius, so the corners are those a whole-image search finds).
OBJECT_CROP_PAD_PX = 8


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
        edge_aware: bool = True,
        stages: StageObserver | None = None,
    ) -> None:
        """``flow_fallback``: objects the VO cannot carry take dense flow around them (else the
        sparse 2D fallback of ``sparse``). ``transfer_3d``: carry objects through 3D where the
        VO can (else every object goes the 2D way: homography, then flow; the VO still runs for
        the tracks and the offload-policy signals). ``appearance``: a flow-carried mask is
        refined near its contour by the object's colour model (``appearance``; colour images
        only). ``forward_backward``: that refinement trusts the flow less where its
        forward-backward check fails (a second flow call per object). ``edge_aware``: a
        flow-carried mask is last filtered by the frame's intensities (``appearance.edge_aware``).
        ``stages``: times the tracker's "objects" (motion) and "masks" stages (default: the VO's
        own clock, so one ``take`` gives the whole frame's breakdown)."""
        self.camera = PinholeCamera(intrinsics)
        self.vo = VisualOdometry(self.camera, params)
        self.stages: StageObserver = self.vo.clock if stages is None else stages
        self._sources: list[TrackedMask] = []
        self._order: list[int] = []  # indices of the sources, smallest mask first
        self._source_index = -1
        self._shown: dict[int, ShownMask] = {}
        self._cores: dict[int, np.ndarray] = {}
        self._colours: dict[int, ColourModel | None] = {}
        self._appearance = appearance
        self.support: dict[int, ObjectSupport] = {}
        self._rigid = RigidTransfer(self.vo, self.camera) if transfer_3d else None
        self._homography = HomographyTransfer()
        self._flow = (
            FlowTransfer(
                self.vo, RoiFlowWarp(), forward_backward=forward_backward, edge_aware=edge_aware
            )
            if flow_fallback
            else None
        )
        self._sparse = SparseTransfer()
        strategies: list[Strategy] = [self._homography]
        if self._rigid is not None:
            strategies.insert(0, self._rigid)
        if self._flow is not None:
            strategies.append(self._flow)
        self._strategies = tuple(strategies)  # each may decline an object; then ``_sparse``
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
        if self._rigid is not None:
            self._rigid.reset()
        self._homography.reset()
        self.vo.pinned = {frame_index} if frame is not None else set()
        if frame is not None:
            self._add_object_features(frame)
            self._label(frame, label_points(self._sources, frame.xy))

    def predict(self, frame_index: int, image: np.ndarray) -> list[TrackedMask]:
        frame = self._frame(frame_index, image)
        source = self.vo.frames.get(self._source_index)
        self.support = {}
        with self.stages.stage("objects"):
            matched = None if source is None or frame is None else shared_tracks(source, frame)
        if self._flow is not None:
            self._flow.new_frame()
        carried: dict[int, Carried] = {}
        for position in self._order:
            obj = self._sources[position]
            if frame is None or source is None:
                hold = TransferMethod.HOLD
                result = Carried(mask=obj.mask, method=hold, support=ObjectSupport(0, hold))
            elif source.index == frame.index:
                edge = ObjectSupport(0, TransferMethod.EDGE, reprojection_px=0.0)
                result = Carried(mask=obj.mask, method=obj.method, support=edge)
            else:
                assert matched is not None
                result = self._carry(obj, source, frame, matched, image)
            self.support[obj.instance_id] = result.support
            carried[position] = result
        results = [carried[i] for i in range(len(self._sources))]
        with self.stages.stage("masks"):
            occluded = self._occlude(results)
            if frame is not None and frame.index != self._source_index:
                occluded = self._resolve_overlaps(frame, image, results, occluded)
            masks = [
                replace(obj, mask=mask, method=c.method)
                for obj, c, mask in zip(self._sources, results, occluded, strict=True)
            ]
            if frame is not None:
                for m, c in zip(masks, results, strict=True):
                    soft = m.mask if c.soft is None else c.soft
                    self._shown[m.instance_id] = ShownMask(frame.index, soft)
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
            labelled = self._labelled_by_result(frame, valid)
            new &= ~labelled
            new[new] = self._far_from(frame, labelled, new)
        vo = {k: s for k, s in self.support.items() if s.method == TransferMethod.VO}
        return TrackerSignals(
            has_edge_result=has_result,
            new_content_share=float(new.sum()) / max(1, int(valid.sum())),
            new_content_xy=frame.xy[new].astype(np.float32).reshape(-1, 2),
            static_ids=frozenset(vo),
            confidence={k: min(1.0, s.points / VO_CONFIDENT_POINTS) for k, s in vo.items()},
        )

    # -- internals ----------------------------------------------------------------------------

    def _carry(
        self, obj: TrackedMask, source: VoFrame, frame: VoFrame,
        matched: tuple[np.ndarray, np.ndarray], image: np.ndarray,
    ) -> Carried:  # fmt: skip
        """The object's mask on ``frame`` (whose (H, W, 3) uint8 BGR or (H, W) grey image is
        ``image``) by the first strategy that carries it; ``matched``: the tracks the two
        frames share (``shared_tracks``)."""
        with self.stages.stage("objects"):
            view = self._view(obj, source, frame, matched, image)
        for strategy in self._strategies:
            with self.stages.stage("objects"):
                motion = strategy.fit(view)
            if motion is None:
                continue
            with self.stages.stage("masks"):
                result = strategy.draw(view, motion)
            if result is not None:
                return result
        with self.stages.stage("masks"):
            return self._sparse.draw(view, self._sparse.fit(view))

    def _view(
        self, obj: TrackedMask, source: VoFrame, frame: VoFrame,
        matched: tuple[np.ndarray, np.ndarray], image: np.ndarray,
    ) -> ObjectView:  # fmt: skip
        """``obj`` as ``frame`` sees it: the shared tracks that start inside its mask."""
        src_all, dst_all = matched
        px = pixel_indices(source.xy[src_all], obj.mask.shape)
        pick = obj.mask[px[:, 1], px[:, 0]]
        src_i, dst_i = src_all[pick], dst_all[pick]
        core = self._core(obj)
        in_core = core[px[pick, 1], px[pick, 0]] > 0
        fit_src, fit_dst = (
            (src_i[in_core], dst_i[in_core]) if in_core.sum() >= CORE_TRACKS else (src_i, dst_i)
        )
        return ObjectView(
            obj=obj, source=source, frame=frame, image=image, src_i=src_i, dst_i=dst_i,
            fit_src_xy=source.xy[fit_src].reshape(-1, 2),
            fit_dst_xy=frame.xy[fit_dst].reshape(-1, 2), core=core,
            shown=self._shown.get(obj.instance_id), colour=self._colours.get(obj.instance_id),
        )  # fmt: skip

    def _labelled_by_result(self, frame: VoFrame, valid: np.ndarray) -> np.ndarray:
        """(N,) bool: ``frame``'s live features (``valid``, an (N,) bool) whose tracks the last
        edge result labelled (they started on its frame or before)."""
        return valid & (self.vo.map.first_frame[frame.rows] <= self._source_index)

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

    def _core(self, obj: TrackedMask) -> np.ndarray:
        """``core_mask`` of a source object (computed once per edge result)."""
        core = self._cores.get(obj.instance_id)
        if core is None:
            core = self._cores[obj.instance_id] = core_mask(obj.mask)
        return core

    def _resolve_overlaps(
        self, frame: VoFrame, image: np.ndarray, carried: Sequence[Carried],
        masks: list[np.ndarray],
    ) -> list[np.ndarray]:  # fmt: skip
        """``masks`` (in the sources' order) with each overlap of two objects whose depth order
        is unknown (one or both have no depth) given to the one whose tracks, labelled by the
        last result, lie in it (``OVERLAP_MIN_TRACKS``, ``OVERLAP_TRACK_RATIO``), else to the one
        whose colours it shows (``_behind_by_colour``); overlaps without either evidence stay in
        both masks."""
        if len(masks) < 2 or all(math.isfinite(c.depth) for c in carried):
            return masks
        labelled = self._labelled_by_result(frame, self.vo.map.valid(frame.rows, frame.uids))
        labels = self.vo.map.label[frame.rows[labelled]]
        px = pixel_indices(frame.xy[labelled], masks[0].shape)
        boxes = [padded_box(m, 0) for m in masks]
        ids = [obj.instance_id for obj in self._sources]
        out = list(masks)
        for i, j in itertools.combinations(range(len(masks)), 2):
            a, b = boxes[i], boxes[j]
            if a is None or b is None or all(math.isfinite(carried[k].depth) for k in (i, j)):
                continue
            x0, y0, x1, y1 = max(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), min(a[3], b[3])
            if x0 >= x1 or y0 >= y1:
                continue
            overlap = out[i][y0:y1, x0:x1] & out[j][y0:y1, x0:x1]
            if not overlap.any():
                continue
            near = (px[:, 0] >= x0) & (px[:, 0] < x1) & (px[:, 1] >= y0) & (px[:, 1] < y1)
            inside = np.zeros(len(px), bool)
            inside[near] = overlap[px[near, 1] - y0, px[near, 0] - x0]
            count_i = int(np.count_nonzero(labels[inside] == ids[i]))
            count_j = int(np.count_nonzero(labels[inside] == ids[j]))
            if count_i >= OVERLAP_MIN_TRACKS and count_i >= OVERLAP_TRACK_RATIO * count_j:
                behind = j
            elif count_j >= OVERLAP_MIN_TRACKS and count_j >= OVERLAP_TRACK_RATIO * count_i:
                behind = i
            else:
                found = self._behind_by_colour(image, overlap, (x0, y0), ids[i], ids[j])
                if found is None:
                    continue
                behind = i if found == ids[i] else j
            out[behind] = out[behind].copy()
            out[behind][y0:y1, x0:x1] &= ~overlap
        return out

    def _behind_by_colour(
        self, image: np.ndarray, overlap: np.ndarray, origin: tuple[int, int], a: int, b: int
    ) -> int | None:
        """Which of objects ``a`` and ``b`` (ids) is behind in ``overlap`` (a bool crop of the
        frame at ``origin``), by their colour models: the pixels there show the front object, so
        its model takes them for its own and the other's for background. None when either has
        no model or the two do not differ by OVERLAP_COLOUR_MARGIN."""
        models = self._colours.get(a), self._colours.get(b)
        if image.ndim != 3 or models[0] is None or models[1] is None:
            return None
        x0, y0 = origin
        h, w = overlap.shape
        index = colour_index(image[y0 : y0 + h, x0 : x0 + w][overlap])
        pa, pb = (float(np.mean(m.probability[index])) for m in models)
        if pa - pb >= OVERLAP_COLOUR_MARGIN:
            return b
        if pb - pa >= OVERLAP_COLOUR_MARGIN:
            return a
        return None

    @staticmethod
    def _occlude(carried: Sequence[Carried]) -> list[np.ndarray]:
        """The (H, W) bool masks with nearer objects (smaller depth) cut out of farther ones;
        input order kept. Objects of unknown depth (inf) neither cut nor are cut."""
        order = sorted(range(len(carried)), key=lambda i: carried[i].depth)
        taken = None
        out: dict[int, np.ndarray] = {}
        for i in order:
            mask = carried[i].mask
            if math.isfinite(carried[i].depth):
                if taken is not None:
                    mask = mask & ~taken
                taken = mask.copy() if taken is None else taken | mask
            out[i] = mask
        return [out[i] for i in range(len(carried))]
