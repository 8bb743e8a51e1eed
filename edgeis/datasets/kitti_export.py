"""Write a source with ground-truth camera poses (a synthetic scene) as a KITTI odometry folder,
so the device's VO is scored on it the way it is on KITTI (``kitti:<dir>``, ``datasets.kitti``):

    python -m edgeis.datasets.kitti_export synthetic:medium:seed=1:motion=fast OUT
        [--frames 60] [--step 3]

``--step 3`` takes every third frame of the 30 fps synthetic camera: KITTI's 10 fps.
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

from edgeis.datasets.base import FrameSource
from edgeis.runtime import CommandParser


def _row(matrix: np.ndarray) -> str:
    """One line of 12 numbers: the top 3 x 4 of a matrix, row-major."""
    return " ".join(f"{v:.9e}" for v in matrix[:3, :4].ravel())


def write_kitti(
    source: FrameSource, folder: str | Path, *, frames: int | None = None, step: int = 1
) -> int:
    """Write frames 0, ``step``, 2 ``step``, ... of ``source`` (at most ``frames`` of them) as
    a KITTI odometry folder: ``image_l/`` grey PNGs, ``calib.txt`` (P0 = P1 = [K | 0]) and
    ``poses.txt`` (camera -> world, the first written frame being the world, as in KITTI).

    Returns the number of frames written. ValueError when ``step`` or ``frames`` is under 1,
    ``image_l/`` already holds files, the source has no frame to write or a frame lacks a
    ground-truth camera pose.
    """
    if step < 1:
        raise ValueError(f"step must be >= 1, got {step}")
    if frames is not None and frames < 1:
        raise ValueError(f"frames must be >= 1, got {frames}")
    indices = list(range(0, len(source), step))[:frames]
    if not indices:
        raise ValueError(f"{source.ref}: no frames to write")
    folder = Path(folder)
    images = folder / "image_l"
    if images.is_dir() and any(images.iterdir()):
        raise ValueError(f"{images} is not empty: write to a new folder")
    images.mkdir(parents=True, exist_ok=True)
    k = source.intrinsics
    P = np.array([[k.fx, 0.0, k.cx, 0.0], [0.0, k.fy, k.cy, 0.0], [0.0, 0.0, 1.0, 0.0]])
    (folder / "calib.txt").write_text(f"P0: {_row(P)}\nP1: {_row(P)}\n")
    rows, first_cw = [], None
    for number, index in enumerate(indices):
        frame = source.frame(index)
        if frame.truth is None or frame.truth.T_cw is None:
            raise ValueError(f"{source.ref}: frame {index} has no ground-truth camera pose")
        first_cw = frame.truth.T_cw if first_cw is None else first_cw
        rows.append(_row(first_cw @ np.linalg.inv(frame.truth.T_cw)))
        gray = cv2.cvtColor(frame.image, cv2.COLOR_BGR2GRAY)
        cv2.imwrite(str(images / f"{number:06d}.png"), gray)
    (folder / "poses.txt").write_text("\n".join(rows) + "\n")
    return len(indices)


def main(argv: list[str] | None = None) -> int:
    """``python -m edgeis.datasets.kitti_export SOURCE OUT [--frames N] [--step K]``."""
    from edgeis.datasets.spec import open_source

    parser = CommandParser(
        prog="python -m edgeis.datasets.kitti_export",
        description="write a source with ground-truth camera poses as a KITTI odometry folder",
    )
    parser.add_argument("source", help="source spec, e.g. synthetic:medium:seed=1:motion=fast")
    parser.add_argument("out", type=Path, help="folder to write (image_l/, calib.txt, poses.txt)")
    parser.add_argument("--frames", type=int, help="at most this many frames")
    parser.add_argument("--step", type=int, default=1, help="write every step-th frame")
    args = parser.parse_args(argv)
    try:
        source = open_source(args.source)
        written = write_kitti(source, args.out, frames=args.frames, step=args.step)
    except (ValueError, OSError) as error:
        print(f"kitti_export: {error}", file=sys.stderr)
        return 2
    print(f"wrote {written} frames to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
