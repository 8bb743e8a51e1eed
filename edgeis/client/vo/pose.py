"""Camera pose from 2D-3D matches: PnP RANSAC, then robust reprojection refinement (Eq. 4);
a moving object's own rigid motion the same way (``solve_object_pose``, Eq. 6).

Refinement minimises the Huber-weighted reprojection error over the 6 pose parameters by
Gauss-Newton on a left-multiplied se(3) update (iteratively re-weighted least squares).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class PoseResult:
    """T_cw: (4, 4) world -> camera; inliers: (N,) bool over the input matches; rms_px: RMS
    reprojection error of the inliers after refinement (pixels)."""

    T_cw: np.ndarray
    inliers: np.ndarray
    rms_px: float


def to_matrix(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    """(4, 4) transform of a Rodrigues vector and a translation."""
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, np.float64).reshape(3))[0]
    T[:3, 3] = np.asarray(tvec, np.float64).reshape(3)
    return T


def centre(T_cw: np.ndarray) -> np.ndarray:
    """(3,) camera centre in the world of a (4, 4) world -> camera transform."""
    return -T_cw[:3, :3].T @ T_cw[:3, 3]


def reprojection_errors(
    T_cw: np.ndarray, K: np.ndarray, xyz: np.ndarray, uv: np.ndarray
) -> np.ndarray:
    """(N,) pixel distance between (N, 2) ``uv`` and the projections of (N, 3) world ``xyz``."""
    pc = xyz @ T_cw[:3, :3].T + T_cw[:3, 3]
    z = np.where(pc[:, 2] > 1e-9, pc[:, 2], np.nan)
    proj = np.stack([K[0, 0] * pc[:, 0] / z + K[0, 2], K[1, 1] * pc[:, 1] / z + K[1, 2]], 1)
    err = np.linalg.norm(proj - uv, axis=1)
    return np.where(np.isnan(err), np.inf, err)


def refine_pose(
    T_cw: np.ndarray, K: np.ndarray, xyz: np.ndarray, uv: np.ndarray, *, huber_px: float = 2.0,
    iterations: int = 6,
) -> np.ndarray:  # fmt: skip
    """``T_cw`` refined on (N, 3) world points and their (N, 2) pixels with a Huber kernel."""
    T = T_cw.copy()
    fx, fy = K[0, 0], K[1, 1]
    for _ in range(iterations):
        pc = xyz @ T[:3, :3].T + T[:3, 3]
        front = pc[:, 2] > 1e-6
        if front.sum() < 4:
            break
        x, y, z = pc[front, 0], pc[front, 1], pc[front, 2]
        r = np.stack([fx * x / z + K[0, 2], fy * y / z + K[1, 2]], 1) - uv[front]
        norm = np.linalg.norm(r, axis=1)
        w = np.where(norm <= huber_px, 1.0, huber_px / np.maximum(norm, 1e-12))
        zi, zi2 = 1.0 / z, 1.0 / (z * z)
        # d(pixel)/d(point in camera), then d(point)/d(xi) = [I | -[p]x] for a left update.
        ju = np.zeros((len(z), 6))
        jv = np.zeros((len(z), 6))
        ju[:, 0], ju[:, 2] = fx * zi, -fx * x * zi2
        ju[:, 3], ju[:, 4], ju[:, 5] = -fx * x * y * zi2, fx * (1 + x * x * zi2), -fx * y * zi
        jv[:, 1], jv[:, 2] = fy * zi, -fy * y * zi2
        jv[:, 3], jv[:, 4], jv[:, 5] = -fy * (1 + y * y * zi2), fy * x * y * zi2, fy * x * zi
        J = np.concatenate([ju, jv])
        res = np.concatenate([r[:, 0], r[:, 1]])
        ww = np.concatenate([w, w])
        H = J.T @ (J * ww[:, None]) + 1e-6 * np.eye(6)
        delta = -np.linalg.solve(H, J.T @ (ww * res))
        update = to_matrix(delta[3:], delta[:3])
        T = update @ T
        if np.linalg.norm(delta) < 1e-6:  # 1e-6 rad and 1e-6 median depths: converged
            break
    return T


def solve_pose(
    xyz: np.ndarray, uv: np.ndarray, K: np.ndarray, *, prior: np.ndarray | None = None,
    threshold_px: float = 3.0, min_inliers: int = 12, iterations: int = 100,
) -> PoseResult | None:  # fmt: skip
    """Camera pose from (N, 3) world points seen at (N, 2) pixels; None when unsupported.

    ``prior`` (a (4, 4) T_cw, e.g. a constant-velocity guess) seeds RANSAC's iterative solver,
    which draws ``iterations`` samples (twice that without a prior).
    """
    if len(xyz) < max(6, min_inliers):
        return None
    obj = xyz.astype(np.float64).reshape(-1, 1, 3)
    img = uv.astype(np.float64).reshape(-1, 1, 2)
    if prior is not None:
        rvec0 = cv2.Rodrigues(prior[:3, :3])[0]
        tvec0 = prior[:3, 3].reshape(3, 1).copy()
        ok, rvec, tvec, idx = cv2.solvePnPRansac(
            obj, img, K, None, rvec0, tvec0, True, iterations, threshold_px, 0.99,
            flags=cv2.SOLVEPNP_ITERATIVE,
        )  # fmt: skip
    else:
        ok, rvec, tvec, idx = cv2.solvePnPRansac(
            obj, img, K, None, iterationsCount=2 * iterations, reprojectionError=threshold_px,
            confidence=0.99, flags=cv2.SOLVEPNP_EPNP,
        )  # fmt: skip
    if not ok or idx is None or len(idx) < min_inliers:
        return None
    T = refine_pose(to_matrix(rvec, tvec), K, xyz[idx.ravel()], uv[idx.ravel()])
    err = reprojection_errors(T, K, xyz, uv)
    inliers = err < threshold_px
    if inliers.sum() < min_inliers:
        return None
    T = refine_pose(T, K, xyz[inliers], uv[inliers])
    err = reprojection_errors(T, K, xyz, uv)
    inliers = err < threshold_px
    rms = float(np.sqrt(np.mean(err[inliers] ** 2))) if inliers.any() else float("inf")
    return PoseResult(T_cw=T, inliers=inliers, rms_px=rms)


MIN_OBJECT_PNP_POINTS = 8  # a moving object's own PnP needs this many points to be trusted
OBJECT_PNP_ITERATIONS = 30  # >= 90 % inliers wanted: 30 samples of 4 find them (odds 0.9999)


def solve_object_pose(
    points: np.ndarray, uv: np.ndarray, K: np.ndarray, *, camera_motion: np.ndarray,
    threshold_px: float, min_inlier_share: float,
) -> PoseResult | None:  # fmt: skip
    """A moving object's own rigid motion (paper Eq. 6): PnP on its (N, 3) points in the source
    camera and the (N, 2) pixels they are tracked at now, seeded by ``camera_motion`` (the
    (4, 4) source camera -> current camera motion of the background).

    ``T_cw`` of the result maps the source camera to the current one for the object. None with
    fewer than MIN_OBJECT_PNP_POINTS points, or when under ``min_inlier_share`` of them fit one
    motion within ``threshold_px`` (no rigid body seen from here).
    """
    if len(points) < MIN_OBJECT_PNP_POINTS:
        return None
    result = solve_pose(
        points, uv, K, prior=camera_motion, threshold_px=threshold_px,
        min_inliers=MIN_OBJECT_PNP_POINTS, iterations=OBJECT_PNP_ITERATIONS,
    )  # fmt: skip
    if result is None or result.inliers.mean() < min_inlier_share:
        return None
    return result
