"""``vo`` and ``vo-object``: an object's source contour carried through 3D (paper III-B, III-C).

Where the camera is localised in both frames (one map) and the object has >= MIN_CARRIED_POINTS
in-mask points with depth: when its points reproject where they are seen now under the camera's
motion (median error <= STATIC_REPROJECTION_PX) it is static and its contour is projected by
that motion (``vo``); when they do not but >= MIN_OBJECT_PNP_POINTS of them fit one rigid motion
of their own (the object PnP, ``edgeis.client.vo.pose.solve_object_pose``) it is projected by
that (``vo-object``). The contour is extended beyond the image border where the source mask
touched it (``mask_prediction``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from edgeis.client.interfaces import TrackedMask, TransferMethod
from edgeis.client.transfer.labels import pixel_indices, touches_border
from edgeis.client.transfer.mask_prediction import (
    SourceContours,
    k_nearest,
    project_contours,
    source_contours,
)
from edgeis.client.transfer.strategy import (
    RIGID_INLIER_SHARE,
    RIGID_PX,
    Carried,
    ObjectSupport,
    ObjectView,
)
from edgeis.client.vo.frame import VoFrame
from edgeis.client.vo.odometry import VisualOdometry
from edgeis.client.vo.pinhole import PinholeCamera, invert, transform
from edgeis.client.vo.pose import MIN_OBJECT_PNP_POINTS, reprojection_errors, solve_object_pose

MIN_OBJECT_POINTS = 3  # paper III-B: fewer points than this cannot give an object's pose
# An object is carried through 3D only with this many in-mask points with depth: with a few,
# the reprojection check passes a deforming object whose points happen to agree (a running
# dog on DAVIS taken for static), and its contour is then projected as a rigid one.
MIN_CARRIED_POINTS = 8
STATIC_REPROJECTION_PX = 3.0  # median error above which an object is taken to move
DEPTH_OUTLIER_LOG = 0.25  # |log(depth / neighbours' median)| beyond which a depth is not used
DEPTH_NEIGHBOURS = 5
CORE_SHARE = 0.3  # depth from the points well inside the mask when they are this share
BORDER_EXTENSION_PX = 160  # a mask cut by the image border is taken to go on this far


@dataclass(frozen=True)
class ObjectMotion:
    """A moving object's motion: ``to_frame`` (4, 4) source camera -> current camera for the
    object, the reprojection error (px) of its points under it, and the inliers of its own
    PnP (0: the PnP failed or was not tried, and ``to_frame`` is the camera's motion)."""

    to_frame: np.ndarray
    reprojection_px: float
    inliers: int


@dataclass(frozen=True)
class RigidPlan:
    """How to carry an object through 3D: ``to_frame`` (4, 4) source camera -> current camera,
    the reprojection error (px, nan: static), whether it is static, and the (K, 2) pixels
    ``xy`` and (K,) depths ``z`` (source camera) of its depth features."""

    to_frame: np.ndarray
    reprojection_px: float
    static: bool
    xy: np.ndarray
    z: np.ndarray


class RigidTransfer:
    """The 3D strategy over ``vo``'s map, seen through ``camera``."""

    def __init__(self, vo: VisualOdometry, camera: PinholeCamera) -> None:
        self.vo = vo
        self.camera = camera
        self._contours: dict[int, SourceContours | None] = {}
        self._not_rigid: set[int] = set()  # objects whose own PnP failed since the edge result

    def reset(self) -> None:
        """A new edge result: contours are traced again and every object's PnP tried again."""
        self._contours = {}
        self._not_rigid = set()

    def fit(self, view: ObjectView) -> RigidPlan | None:
        """The plan, or None when the two frames are not both localised in one map, the object
        has too few points with depth, or it moves without a rigid fit of its own."""
        source, frame = view.source, view.frame
        if source.T_cw is None or frame.T_cw is None or source.epoch != frame.epoch:
            return None
        moved = self._object_motion(view)
        static = moved is None
        if moved is not None:
            to_frame, error, support = moved.to_frame, moved.reprojection_px, moved.inliers
        else:
            to_frame, error, support = frame.T_cw @ invert(source.T_cw), math.nan, 0
        xy, z = self._object_depths(view.obj, source, view.core)
        if len(z) < MIN_CARRIED_POINTS or not (support > 0 or static):
            return None
        return RigidPlan(to_frame=to_frame, reprojection_px=error, static=static, xy=xy, z=z)

    def draw(self, view: ObjectView, plan: RigidPlan) -> Carried | None:
        """The projected contour, or None when nothing of it lands in front of the camera."""
        contours = self._source_contours(view.obj)
        if contours is None:
            return None
        projected = project_contours(contours, plan.to_frame, plan.xy, plan.z, self.camera)
        if projected is None:
            return None
        method = TransferMethod.VO if plan.static else TransferMethod.VO_OBJECT
        support = ObjectSupport(
            points=len(plan.z), method=method, reprojection_px=plan.reprojection_px
        )
        return Carried(mask=projected.mask, method=method, support=support, depth=projected.depth)

    def _source_contours(self, obj: TrackedMask) -> SourceContours | None:
        """The source object's contours (traced once per edge result), extended beyond the
        image border where the mask touches it."""
        if obj.instance_id not in self._contours:
            border = BORDER_EXTENSION_PX if touches_border(obj.mask) else 0
            self._contours[obj.instance_id] = source_contours(obj.mask, border)
        return self._contours[obj.instance_id]

    def _object_depths(
        self, obj: TrackedMask, source: VoFrame, core: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (K, 2) and depths (K,) in the source camera of the object's features that
        carry its depth: those with a 3D point well inside the mask (in ``core``: an LK window
        at the contour follows the occluding edge, and its point lands at the wrong depth), all
        in-mask ones when too few are (under CORE_SHARE of them); depths far from those of
        their neighbours are dropped."""
        px = pixel_indices(source.xy, obj.mask.shape)
        inside = np.nonzero(obj.mask[px[:, 1], px[:, 0]])[0]
        if not len(inside):
            return np.zeros((0, 2)), np.zeros(0)
        depth = self.vo.depth_of(source, inside)
        has = np.isfinite(depth) & (depth > 0)
        in_core = has & (core[px[inside, 1], px[inside, 0]] > 0)
        # A thin object has few points that deep inside; bunched, they cannot give a long or
        # slanted object its depth along it, so then all in-mask points are used.
        enough = max(MIN_OBJECT_POINTS, CORE_SHARE * has.sum())
        use = in_core if in_core.sum() >= enough else has
        xy, z = source.xy[inside[use]].astype(np.float64), depth[use]
        if len(z) > DEPTH_NEIGHBOURS:
            # A point far from the depth of its image neighbours is an outlier (a slanted or
            # long object changes depth smoothly along it, so no global median is used).
            local = np.median(z[k_nearest(xy, DEPTH_NEIGHBOURS)], axis=1)
            agree = np.abs(np.log(z / local)) <= DEPTH_OUTLIER_LOG
            if agree.sum() >= MIN_OBJECT_POINTS:
                xy, z = xy[agree], z[agree]
        return xy, z

    def _object_motion(self, view: ObjectView) -> ObjectMotion | None:
        """The object's own rigid motion from the source camera to the current one: the object
        PnP on its points (source-camera coordinates) and where they are tracked now.

        None when the camera's motion already explains the points (a static object: median
        error <= STATIC_REPROJECTION_PX; also when there are too few points to tell). A moving
        object without a consistent fit gets zero inliers (its points are no rigid body seen
        from here: the 2D transfer takes it); its PnP is not tried again until the next edge
        result (points triangulated while it moved do not become consistent later, and the PnP
        is the costliest step of a frame).
        """
        source, frame, src_i, dst_i = view.source, view.frame, view.src_i, view.dst_i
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
        instance_id = view.obj.instance_id
        if valid.sum() >= MIN_OBJECT_PNP_POINTS and instance_id not in self._not_rigid:
            result = solve_object_pose(
                points, uv, self.camera.K, camera_motion=camera_motion, threshold_px=RIGID_PX,
                min_inlier_share=RIGID_INLIER_SHARE,
            )  # fmt: skip
            if result is not None:
                return ObjectMotion(result.T_cw, result.rms_px, int(result.inliers.sum()))
            self._not_rigid.add(instance_id)
        return ObjectMotion(camera_motion, float(np.median(errors)), 0)
