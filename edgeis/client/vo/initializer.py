"""Two-view initialisation (III-A): essential matrix by RANSAC on background matches, R and t,
a two-view bundle adjustment of them, triangulation. The first frame is the world frame; the
median scene depth is set to 1.

A background that is one plane (a floor, a table top, a wall) fits a homography as well as an
essential matrix, which then has no unique solution: ``initialise_planar`` decomposes the
homography instead (as ORB-SLAM does) and picks among its solutions the one under which the most
of all the shared tracks, the objects' included, triangulate."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class TwoViewResult:
    """T_cw of the second view (first view = identity); xyz: (N, 3) world points of the input
    matches, nan where triangulation failed (behind a camera, too little parallax, outlier)."""

    T_cw: np.ndarray
    xyz: np.ndarray
    good: int


def triangulate(
    K: np.ndarray, T0: np.ndarray, T1: np.ndarray, uv0: np.ndarray, uv1: np.ndarray,
    *, min_angle_deg: float = 1.0, max_error_px: float = 2.0,
) -> np.ndarray:  # fmt: skip
    """(N, 3) world points seen at (N, 2) ``uv0`` in T0 and ``uv1`` in T1; nan rows rejected
    (behind either camera, parallax angle under ``min_angle_deg``, reprojection over the limit)."""
    if len(uv0) == 0:
        return np.zeros((0, 3))
    P0, P1 = K @ T0[:3], K @ T1[:3]
    X = cv2.triangulatePoints(P0, P1, uv0.T.astype(np.float64), uv1.T.astype(np.float64))
    with np.errstate(divide="ignore", invalid="ignore"):
        xyz = (X[:3] / X[3]).T
    bad = ~np.isfinite(xyz).all(1)
    xyz[bad] = 0.0
    for T, uv in ((T0, uv0), (T1, uv1)):
        pc = xyz @ T[:3, :3].T + T[:3, 3]
        bad |= pc[:, 2] <= 1e-6
        with np.errstate(divide="ignore", invalid="ignore"):
            proj = (pc @ K.T)[:, :2] / pc[:, 2:3]
        bad |= ~(np.linalg.norm(proj - uv, axis=1) < max_error_px)
    c0, c1 = -T0[:3, :3].T @ T0[:3, 3], -T1[:3, :3].T @ T1[:3, 3]
    r0, r1 = xyz - c0, xyz - c1
    cos = (r0 * r1).sum(1) / np.maximum(
        np.linalg.norm(r0, axis=1) * np.linalg.norm(r1, axis=1), 1e-12
    )
    bad |= cos > np.cos(np.radians(min_angle_deg))
    xyz[bad] = np.nan
    return xyz


def initialise(
    K: np.ndarray, uv0: np.ndarray, uv1: np.ndarray, *, min_points: int = 50
) -> TwoViewResult | None:
    """Relative pose and points from (N, 2) background matches of two views; None if weak."""
    if len(uv0) < max(8, min_points):
        return None
    E, inl = cv2.findEssentialMat(uv0, uv1, K, cv2.RANSAC, 0.999, 1.0)
    if E is None or E.shape != (3, 3):
        return None
    _, R, t, inl = cv2.recoverPose(E, uv0, uv1, K, mask=inl)
    T1 = np.eye(4)
    T1[:3, :3], T1[:3, 3] = R, t.ravel()
    return _refined(K, T1, uv0, uv1, inl.ravel() > 0, min_points)


PLANAR_RANSAC_PX = 2.0  # homography inlier threshold of the planar initialisation
PLANAR_AMBIGUITY = 0.75  # the runner-up solution must explain under this share of the best's tracks


def initialise_planar(
    K: np.ndarray, uv0: np.ndarray, uv1: np.ndarray, witness0: np.ndarray,
    witness1: np.ndarray, *, min_points: int = 50,
) -> TwoViewResult | None:  # fmt: skip
    """Relative pose and points from (N, 2) background matches that one plane explains.

    The RANSAC homography of the matches is decomposed into its (up to four) rotations,
    translations and plane normals; each candidate pose triangulates the (M, 2) ``witness0`` /
    ``witness1`` matches (all tracks shared by the two views: points off the plane tell the
    candidates apart, as only the true motion lets them triangulate in front of both cameras
    with a small reprojection error). The best candidate must triangulate ``min_points`` and
    the runner-up under PLANAR_AMBIGUITY of its count; otherwise (a pure rotation gives no
    parallax, a weak pair two near-equal candidates) None. The pose is then refined like the
    essential matrix's on the plane's inliers. ``xyz`` is for the background matches.
    """
    if len(uv0) < max(8, min_points):
        return None
    H, inl = cv2.findHomography(uv0, uv1, cv2.RANSAC, PLANAR_RANSAC_PX)
    if H is None:
        return None
    _, rotations, translations, _ = cv2.decomposeHomographyMat(H, K)
    candidates, counts = [], []
    for R, t in zip(rotations, translations, strict=True):
        T1 = np.eye(4)
        T1[:3, :3], T1[:3, 3] = R, t.ravel()
        candidates.append(T1)
        xyz = triangulate(K, np.eye(4), T1, witness0, witness1)
        counts.append(int(np.isfinite(xyz[:, 0]).sum()))
    order = np.argsort(counts)[::-1]
    best = counts[order[0]]
    runner_up = counts[order[1]] if len(order) > 1 else 0
    if best < min_points or runner_up >= PLANAR_AMBIGUITY * best:
        return None
    return _refined(K, candidates[order[0]], uv0, uv1, inl.ravel() > 0, min_points)


def _refined(
    K: np.ndarray, T1: np.ndarray, uv0: np.ndarray, uv1: np.ndarray, inliers: np.ndarray,
    min_points: int,
) -> TwoViewResult | None:  # fmt: skip
    """The two-view result from a first estimate (4, 4) ``T1`` of the second view's pose and
    the (N,) bool RANSAC ``inliers`` among (N, 2) matches ``uv0`` / ``uv1``: triangulation,
    two-view bundle adjustment, triangulation again, scale set to median depth 1; None when
    fewer than ``min_points`` triangulate."""
    xyz = triangulate(K, np.eye(4), T1, uv0, uv1)
    xyz[~inliers] = np.nan
    good = np.isfinite(xyz[:, 0])
    if good.sum() < min_points:
        return None
    T1, _ = refine_two_view(K, T1, uv0[good], uv1[good], xyz[good, 2])
    T1[:3, 3] /= max(np.linalg.norm(T1[:3, 3]), 1e-12)
    xyz = triangulate(K, np.eye(4), T1, uv0, uv1)
    xyz[~inliers] = np.nan
    count = int(np.isfinite(xyz[:, 0]).sum())
    if count < min_points:
        return None
    scale = 1.0 / float(np.median(xyz[np.isfinite(xyz[:, 0]), 2]))
    xyz *= scale
    T1[:3, 3] *= scale
    return TwoViewResult(T_cw=T1, xyz=xyz, good=count)


def refine_two_view(
    K: np.ndarray, T1: np.ndarray, uv0: np.ndarray, uv1: np.ndarray, depth0: np.ndarray,
    *, iterations: int = 10, huber_px: float = 1.5,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Two-view bundle adjustment of the second view's pose (4, 4) ``T1`` (first view =
    identity) and (N,) depths ``depth0`` of the points seen at (N, 2) ``uv0`` / ``uv1``.

    Each point lies on the first view's ray through its pixel at inverse depth rho; the second
    view's reprojection error (Huber kernel) is minimised over the pose (6) and every rho by
    Levenberg-Marquardt with the points eliminated (Schur complement on a 6 x 6 system).
    Essential-matrix RANSAC fits a handful of points exactly; this uses all of them, which
    removes most of the rotation that a small baseline lets the minimal solution mistake for
    translation. Returns the refined T1 and depths (the scale is left free: renormalise after).
    """
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    rays = np.column_stack([(uv0[:, 0] - cx) / fx, (uv0[:, 1] - cy) / fy, np.ones(len(uv0))])
    rho = 1.0 / depth0
    T = T1.copy()
    damping = 1e-3

    def cost(T: np.ndarray, rho: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        p = (rays / rho[:, None]) @ T[:3, :3].T + T[:3, 3]
        z = np.where(p[:, 2] > 1e-6, p[:, 2], 1e-6)
        r = np.stack([fx * p[:, 0] / z + cx, fy * p[:, 1] / z + cy], 1) - uv1
        n = np.linalg.norm(r, axis=1)
        c = np.where(n <= huber_px, 0.5 * n * n, huber_px * (n - 0.5 * huber_px))
        return float(c.sum()), r, p

    current, r, p = cost(T, rho)
    for _ in range(iterations):
        x, y, z = p[:, 0], p[:, 1], np.maximum(p[:, 2], 1e-6)
        n = np.linalg.norm(r, axis=1)
        w = np.where(n <= huber_px, 1.0, huber_px / np.maximum(n, 1e-12))
        zi, zi2 = 1.0 / z, 1.0 / (z * z)
        # Projection Jacobian (2 x 3 per point) and the pose part for a left update.
        du = np.stack([fx * zi, np.zeros_like(z), -fx * x * zi2], 1)
        dv = np.stack([np.zeros_like(z), fy * zi, -fy * y * zi2], 1)
        ju = np.column_stack([du, -fx * x * y * zi2, fx * (1 + x * x * zi2), -fx * y * zi])
        jv = np.column_stack([dv, -fy * (1 + y * y * zi2), fy * x * y * zi2, fy * x * zi])
        dX = (rays * (-1.0 / (rho * rho))[:, None]) @ T[:3, :3].T  # d(point)/d(rho)
        ku, kv = (du * dX).sum(1), (dv * dX).sum(1)
        Hpp = w * (ku * ku + kv * kv)
        Htp = ju.T * (w * ku) + jv.T * (w * kv)  # (6, N)
        Htt = (ju.T * w) @ ju + (jv.T * w) @ jv
        gt = (ju.T * w) @ r[:, 0] + (jv.T * w) @ r[:, 1]
        gp = w * (ku * r[:, 0] + kv * r[:, 1])
        for _ in range(5):
            hpp = Hpp * (1 + damping) + 1e-12
            S = Htt + damping * np.diag(np.diag(Htt)) - (Htp / hpp) @ Htp.T
            dt = -np.linalg.solve(S, gt - (Htp / hpp) @ gp)
            dp = -(gp + Htp.T @ dt) / hpp
            T_new = _se3(dt) @ T
            rho_new = rho + dp
            if np.all(rho_new > 1e-6):
                new, r_new, p_new = cost(T_new, rho_new)
                if new < current:
                    T, rho, current, r, p = T_new, rho_new, new, r_new, p_new
                    damping = max(damping / 3, 1e-7)
                    break
            damping *= 5
        else:
            break
    return T, 1.0 / rho


def _se3(delta: np.ndarray) -> np.ndarray:
    """(4, 4) transform of a 6-vector (translation, Rodrigues rotation)."""
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(delta[3:].reshape(3, 1))[0]
    T[:3, 3] = delta[:3]
    return T
