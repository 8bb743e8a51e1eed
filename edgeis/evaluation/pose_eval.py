"""Pose accuracy of the device's visual odometry on a sequence with ground-truth camera poses
(the ``kitti:`` path of ``edgeis transfer-eval``: no masks to score there).

Reports the absolute trajectory error after a similarity alignment (Umeyama: monocular VO has
no metric scale) as a share of the distance travelled, and the frame-to-frame relative pose
error: rotation (degrees per frame) and translation direction (degrees).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from edgeis.camera import CameraIntrinsics
from edgeis.client.vo.odometry import TrackingParams, VisualOdometry
from edgeis.client.vo.pinhole import PinholeCamera
from edgeis.client.vo.pose import centre
from edgeis.datasets import FrameSource


@dataclass
class PoseResult:
    """VO poses against the truth on one sequence.

    ate_percent: RMS camera-centre error after similarity alignment over the path length, in
    %; ate_m: the same RMS in metres; rpe_rot_deg: median rotation error per frame (degrees);
    rpe_dir_deg: median angle between true and estimated frame-to-frame translation (degrees);
    posed: frames with a pose in the evaluated map; frames: frames run; posed_share: posed /
    frames; path_m: distance travelled over the posed frames (m); scale: of the alignment.
    """

    sequence: str
    tracker: str
    ate_percent: float
    ate_m: float
    rpe_rot_deg: float
    rpe_dir_deg: float
    posed: int
    frames: int
    path_m: float
    posed_share: float = math.nan
    scale: float = math.nan
    per_frame_error_m: list[float] = field(default_factory=list)


def align_similarity(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Scale s, (3, 3) rotation R and (3,) translation t minimising |dst - (s R src + t)|^2 over
    (N, 3) corresponding points (Umeyama 1991)."""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    a, b = src - mu_s, dst - mu_d
    U, S, Vt = np.linalg.svd(b.T @ a / len(src))
    D = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        D[2, 2] = -1.0
    R = U @ D @ Vt
    var = (a * a).sum() / len(src)
    s = float(np.trace(np.diag(S) @ D) / var) if var > 0 else 1.0
    return s, R, mu_d - s * R @ mu_s


def _angle_deg(R: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))


def evaluate_poses(
    source: FrameSource, intrinsics: CameraIntrinsics, *, frames: int | None = None,
    params: TrackingParams | None = None,
) -> PoseResult:  # fmt: skip
    """Run the VO over ``source`` and score its poses against the ground-truth ``T_cw``.

    Only the frames of the map generation (epoch) with the most posed frames are scored (a
    re-initialisation starts a new scale). Raises ValueError when a frame has no true pose or
    fewer than 3 frames were posed.
    """
    total = len(source) if frames is None else min(frames, len(source))
    vo = VisualOdometry(PinholeCamera(intrinsics), params)
    estimated: dict[int, tuple[int, np.ndarray]] = {}
    truth: dict[int, np.ndarray] = {}
    for index in range(total):
        frame = source.frame(index)
        if frame.truth is None or frame.truth.T_cw is None:
            raise ValueError(f"{source.ref}: frame {index} has no ground-truth pose")
        truth[index] = frame.truth.T_cw
        record = vo.process(index, cv2.cvtColor(frame.image, cv2.COLOR_BGR2GRAY))
        if record.T_cw is not None:
            estimated[index] = (record.epoch, record.T_cw)
    # Poses the initialiser filled in afterwards live in the stored frames.
    for index, record in vo.frames.items():
        if record.T_cw is not None:
            estimated[index] = (record.epoch, record.T_cw)
    if len(estimated) < 3:
        raise ValueError(f"{source.ref}: only {len(estimated)} frames were localised")
    epochs = [e for e, _ in estimated.values()]
    best = max(set(epochs), key=epochs.count)
    posed = sorted(i for i, (e, _) in estimated.items() if e == best)
    est_c = np.array([centre(estimated[i][1]) for i in posed])
    true_c = np.array([centre(truth[i]) for i in posed])
    s, R, t = align_similarity(est_c, true_c)
    error = np.linalg.norm((s * est_c @ R.T + t) - true_c, axis=1)
    path = float(np.linalg.norm(np.diff(true_c, axis=0), axis=1).sum())
    ate = float(np.sqrt(np.mean(error**2)))
    rot, direction = [], []
    for a, b in itertools.pairwise(posed):
        if b != a + 1:
            continue
        rel_true = truth[b] @ np.linalg.inv(truth[a])
        rel_est = estimated[b][1] @ np.linalg.inv(estimated[a][1])
        rot.append(_angle_deg(rel_true[:3, :3].T @ rel_est[:3, :3]))
        t1, t2 = rel_true[:3, 3], rel_est[:3, 3]
        norms = np.linalg.norm(t1) * np.linalg.norm(t2)
        if norms > 1e-12:
            direction.append(math.degrees(math.acos(float(np.clip(t1 @ t2 / norms, -1, 1)))))
    return PoseResult(
        sequence=source.ref, tracker="edgeis", ate_percent=100.0 * ate / max(path, 1e-12),
        ate_m=ate, rpe_rot_deg=float(np.median(rot)) if rot else math.nan,
        rpe_dir_deg=float(np.median(direction)) if direction else math.nan, posed=len(posed),
        frames=total, path_m=path, posed_share=len(posed) / total, scale=s,
        per_frame_error_m=[float(e) for e in error],
    )  # fmt: skip
