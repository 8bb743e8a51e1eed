"""Pinhole projection helpers on ``CameraIntrinsics`` (OpenCV camera frame, pixels, metres)."""

from __future__ import annotations

import numpy as np

from edgeis.camera import CameraIntrinsics


class PinholeCamera:
    """Projects camera-frame points to pixels and back-projects pixels with a depth."""

    def __init__(self, intrinsics: CameraIntrinsics) -> None:
        self.intrinsics = intrinsics
        self.K = intrinsics.matrix

    def project(self, points_c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 2) pixels and (N,) depths z of (N, 3) camera-frame points (z <= 0 gives nan px)."""
        k = self.intrinsics
        z = points_c[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            safe = np.where(z > 1e-9, z, np.nan)
            uv = np.stack(
                [k.fx * points_c[:, 0] / safe + k.cx, k.fy * points_c[:, 1] / safe + k.cy], 1
            )
        return uv, z

    def backproject(self, uv: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """(N, 3) camera-frame points of (N, 2) pixels at (N,) depths z."""
        k = self.intrinsics
        x = (uv[:, 0] - k.cx) / k.fx
        y = (uv[:, 1] - k.cy) / k.fy
        return np.stack([x * depth, y * depth, depth], 1)


def transform(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N, 3) points mapped by the (4, 4) rigid transform ``T``."""
    return points @ T[:3, :3].T + T[:3, 3]


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of a (4, 4) rigid transform."""
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out
