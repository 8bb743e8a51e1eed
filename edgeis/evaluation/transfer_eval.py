"""``edgeis transfer-eval``: how well each tracker carries accurate masks between edge results.

Every ``interval``-th frame gets the ground-truth masks (the "accurate edge result" of the
paper's Fig. 2a), delivered ``delay`` frames later as the device would get them; every other
frame gets the tracker's transferred masks, scored against the ground truth with
``edgeis.scoring``. Results per sequence and tracker: mean IoU, false rate at 0.75,
IoU by distance from the keyframe, and the tracker's per-frame time. A ``kitti:`` sequence has no
masks: it reports the VO's pose accuracy instead (``edgeis.evaluation.pose_eval``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from edgeis.camera import CameraIntrinsics
from edgeis.client.interfaces import MaskTracker, TrackedMask, TransferMethod
from edgeis.client.trackers import TRACKERS, build_tracker
from edgeis.client.trackers.flow import ChainedDisReference
from edgeis.datasets import FrameSource, GroundTruth, open_source
from edgeis.evaluation.pose_eval import PoseResult, evaluate_poses
from edgeis.evaluation.transfer_bound import BOUND_ALL_NAME, BOUND_NAME, BOUNDS
from edgeis.scoring import (
    DEFAULT_MIN_VISIBLE_PX,
    MetricAccumulator,
    Prediction,
    match_instances,
)

SWEEP_MAX_INTERVAL = 30
REFERENCE_NAME = "reference"


@dataclass
class TransferResult:
    """One tracker on one sequence at one interval. Times in ms, IoU in [0, 1]."""

    sequence: str
    tracker: str
    interval: int
    mean_iou: float
    false_rate_075: float
    frames: int
    per_frame_iou: list[float] = field(default_factory=list)
    iou_by_distance: list[float] = field(default_factory=list)  # index d-1: frames d after a key
    ms_median: float = math.nan
    ms_p95: float = math.nan
    methods: dict[str, int] = field(default_factory=dict)
    per_frame_ms: list[float] = field(default_factory=list)  # predict wall time of every frame


def edge_masks(truth: GroundTruth, frame_index: int) -> list[TrackedMask]:
    """The ground truth of one frame as the edge would send it (objects large enough to score)."""
    return [
        TrackedMask(
            instance_id=k,
            class_id=int(truth.classes[k]),
            score=1.0,
            mask=truth.mask(k),
            source_frame=frame_index,
            method=TransferMethod.EDGE,
        )
        for k in truth.visible_ids(DEFAULT_MIN_VISIBLE_PX)
    ]


def evaluate_transfer(
    source: FrameSource,
    tracker: MaskTracker,
    *,
    interval: int,
    delay: int = 0,
    frames: int | None = None,
) -> TransferResult:
    """Run ``tracker`` over ``source`` with edge results every ``interval`` frames.

    The result for keyframe k reaches the tracker just after it predicted frame k + ``delay``.
    Keyframes are not scored; every other frame from the first keyframe on is.
    """
    if interval < 1 or delay < 0:
        raise ValueError(f"interval must be >= 1 and delay >= 0, got {interval} and {delay}")
    total = len(source) if frames is None else min(frames, len(source))
    accumulator = MetricAccumulator()
    per_frame: list[float] = []
    by_distance: dict[int, list[float]] = {}
    times: list[float] = []
    methods: Counter[str] = Counter()
    pending: list[tuple[int, int, object]] = []  # (deliver at, frame index, frame)
    for index in range(total):
        frame = source.frame(index)
        truth = frame.truth
        if truth is None:
            raise ValueError(f"{source.ref}: frame {index} has no ground truth masks")
        started = time.perf_counter()
        shown = tracker.predict(index, frame.image)
        times.append((time.perf_counter() - started) * 1e3)
        distance = index % interval
        if distance:
            score = match_instances([Prediction(m.class_id, m.mask) for m in shown], truth)
            accumulator.add(score)
            value = float(np.mean(list(score.ious.values()))) if score.ious else math.nan
            per_frame.append(value)
            by_distance.setdefault(distance, []).extend(score.ious.values())
            methods.update(m.method for m in shown)
        else:
            pending.append((index + delay, index, frame))
        for item in [p for p in pending if p[0] <= index]:
            pending.remove(item)
            _, key_index, key_frame = item
            tracker.update(key_index, key_frame.image, edge_masks(key_frame.truth, key_index))
    summary = accumulator.summary()
    return TransferResult(
        sequence=source.ref,
        tracker=tracker.name,
        interval=interval,
        mean_iou=float(summary["mean_iou"]),
        false_rate_075=float(summary["false_rate_75"]),
        frames=int(summary["frames"]),
        per_frame_iou=per_frame,
        iou_by_distance=[
            float(np.mean(by_distance[d])) if by_distance.get(d) else math.nan
            for d in range(1, interval)
        ],
        ms_median=float(np.median(times)) if times else math.nan,
        ms_p95=float(np.percentile(times, 95)) if times else math.nan,
        methods=dict(methods),
        per_frame_ms=times,
    )


def expand_datasets(spec: str) -> list[str]:
    """Source specs of one ``--dataset`` value.

    ``synthetic:...`` and ``kitti:...`` pass through; ``davis:<root>`` means every sequence
    under ``<root>/JPEGImages/480p``, ``davis:<root>:<seq>,<seq>`` the ones named.
    """
    kind, _, rest = spec.partition(":")
    if kind != "davis":
        return [spec]
    root, _, names = rest.partition(":")
    if not names:
        folder = Path(root) / "JPEGImages" / "480p"
        if not folder.is_dir():
            raise ValueError(f"no DAVIS sequences under {folder}")
        return [f"davis:{root}:{p.name}" for p in sorted(folder.iterdir()) if p.is_dir()]
    return [f"davis:{root}:{name}" for name in names.split(",") if name]


def with_focal(source: FrameSource, focal: float | None) -> CameraIntrinsics:
    """The source's intrinsics, with fx = fy = ``focal`` pixels when given."""
    k = source.intrinsics
    return k if focal is None else dataclasses.replace(k, fx=focal, fy=focal)


def draw_sweep(results: Sequence[TransferResult], path: Path) -> None:
    """A PNG of mean IoU against frame distance from the keyframe, one line per tracker (the
    mean over sequences at each distance; ``edgeis.evaluation.plots``)."""
    from edgeis.evaluation.plots import plot_transfer_sweep

    span = max((len(r.iou_by_distance) for r in results), default=0)
    curves = {}
    for name in sorted({r.tracker for r in results}):
        rows = [r.iou_by_distance for r in results if r.tracker == name]
        padded = np.array([row + [math.nan] * (span - len(row)) for row in rows], float)
        with np.errstate(all="ignore"):  # a distance no sequence reached stays NaN
            curves[name] = [float(np.nanmean(column)) if np.isfinite(column).any() else math.nan
                            for column in padded.T]  # fmt: skip
    sequences = len({r.sequence for r in results})
    plot_transfer_sweep(curves, path, title_detail=f"{sequences} sequences")


def make_tracker(name: str, source: FrameSource, focal: float | None) -> MaskTracker:
    """The tracker or bound called ``name`` for ``source`` (focal: pixels given to trackers)."""
    if name in BOUNDS:
        return BOUNDS[name](source)
    if name == REFERENCE_NAME:
        return ChainedDisReference()
    return build_tracker(name, intrinsics=with_focal(source, focal))


def add_transfer_eval_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--dataset", action="append", required=True,
        help="synthetic:<preset>[:opts] | davis:<root>[:<seq>,...] | kitti:<dir> (repeatable)",
    )  # fmt: skip
    parser.add_argument("--interval", type=int, default=10, help="frames between edge results")
    parser.add_argument(
        "--trackers", default="edgeis,eaar,edgeduet,flow,hold",
        help=f"comma-separated; also {BOUND_NAME!r}: the part of each object the edge frame saw "
        "(ground truth; synthetic scenes only), which bounds any transfer, and "
        f"{BOUND_ALL_NAME!r}: the part any edge frame so far saw",
    )  # fmt: skip
    parser.add_argument(
        "--reference", action="store_true",
        help=f"add a {REFERENCE_NAME!r} row: each keyframe mask warped by chained full-frame DIS "
        "optical flow (preset medium), the plain dense-flow yardstick",
    )  # fmt: skip
    parser.add_argument("--delay", type=int, default=0, help="frames until an edge result lands")
    parser.add_argument("--frames", type=int, help="at most this many frames per sequence")
    parser.add_argument("--focal", type=float, help="focal length in pixels given to trackers")
    parser.add_argument(
        "--sweep", action="store_true",
        help=f"interval {SWEEP_MAX_INTERVAL}; plot IoU against distance (PNG beside --json)",
    )  # fmt: skip
    parser.add_argument("--json", type=Path, help="write the results here")


def transfer_eval(args: argparse.Namespace) -> int:
    """Run the command; print one line per sequence and tracker."""
    names = [n.strip() for n in args.trackers.split(",") if n.strip()]
    known = (*TRACKERS, *BOUNDS, REFERENCE_NAME)
    for name in names:
        if name not in known:
            raise ValueError(f"unknown tracker {name!r}; known: {', '.join(known)}")
    if args.sweep and args.json is None:
        raise ValueError("--sweep draws its plot beside --json: give --json PATH")
    extra = [REFERENCE_NAME] if args.reference and REFERENCE_NAME not in names else []
    interval = SWEEP_MAX_INTERVAL if args.sweep else args.interval
    specs = [s for d in args.dataset for s in expand_datasets(d)]
    results: list[TransferResult] = []
    print(
        f"{'sequence':<52} {'tracker':<9} {'mIoU':>6} {'false@.75':>9} {'ms p50':>7} {'ms p95':>7}"
    )
    poses: list[PoseResult] = []
    for spec in specs:
        source = open_source(spec)
        if spec.startswith("kitti:"):
            pose = evaluate_poses(source, with_focal(source, args.focal), frames=args.frames)
            poses.append(pose)
            print(
                f"{source.ref[-52:]:<52} {'edgeis':<9} posed {pose.posed_share:6.1%} "
                f"({pose.posed}/{pose.frames} frames), ATE {pose.ate_percent:5.2f} % of "
                f"{pose.path_m:.1f} m ({pose.ate_m:.2f} m RMS, after similarity alignment: "
                f"monocular), RPE {pose.rpe_rot_deg:.3f} deg/frame, translation direction "
                f"{pose.rpe_dir_deg:.2f} deg",
                flush=True,
            )
            continue
        for name in [*names, *extra]:
            tracker = make_tracker(name, source, args.focal)
            result = evaluate_transfer(
                source, tracker, interval=interval, delay=args.delay, frames=args.frames
            )
            results.append(result)
            print(
                f"{source.ref[-52:]:<52} {name:<9} {result.mean_iou:6.3f} "
                f"{result.false_rate_075:9.3f} {result.ms_median:7.1f} {result.ms_p95:7.1f}",
                flush=True,
            )
    for name in [*names, *extra] if results else []:
        mine = [r for r in results if r.tracker == name]
        ms = np.concatenate([r.per_frame_ms for r in mine]) if mine else np.zeros(0)
        p50, p95 = (np.median(ms), np.percentile(ms, 95)) if len(ms) else (math.nan, math.nan)
        print(
            f"{'mean over sequences (ms: all frames)':<52} {name:<9} "
            f"{np.nanmean([r.mean_iou for r in mine]):6.3f} {'':9} {p50:7.1f} {p95:7.1f}"
        )
    if args.json is not None:
        rows = [dataclasses.asdict(r) for r in results] + [dataclasses.asdict(p) for p in poses]
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"results": rows}))
        if args.sweep:
            draw_sweep(results, args.json.with_suffix(".png"))
    return 0
