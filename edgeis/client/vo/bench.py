"""Benchmark: per-frame time of the ``edgeis`` mask tracker at 640 x 480 on one core.

    python -m edgeis.client.vo.bench [--source synthetic:medium:seed=0] [--frames 100]
        [--interval 10] [--core N]

Frames are rendered first; then the tracker runs as in ``edgeis transfer-eval`` (ground-truth
masks every ``interval`` frames, delivered at once) pinned to one CPU core with OpenCV on one
thread. Prints the median and p95 of ``predict`` (the per-frame cost the device pays; wall time,
and the thread's CPU time, which a shared machine inflates less) and the median of each stage:
features (LK tracking, corner top-up), pose (PnP, initialisation, triangulation), objects
(matching each object's tracks, its motion and depths), masks (contour projection, 2D warps and
flow, occlusion, labelling). ``update`` (an edge result arriving, every ``interval`` frames) is
timed apart.
"""

from __future__ import annotations

import argparse
import os
import time

import cv2
import numpy as np

from edgeis.client.tracker import build_tracker
from edgeis.client.vo.mask_tracker import VoMaskTracker
from edgeis.datasets import open_source
from edgeis.evaluation.transfer_eval import edge_masks

STAGES = ("features", "pose", "objects", "masks")
BUDGET_MEDIAN_MS, BUDGET_P95_MS = 15.0, 33.0  # issue 3 targets (paper: 28 ms on an iPhone 11)


def run_benchmark(source_spec: str, frames: int, interval: int) -> dict[str, object]:
    """Per-frame ``predict`` wall ms and CPU ms of this thread (lists), per-stage wall ms (dict
    of lists), ``update`` wall ms (list)."""
    source = open_source(source_spec)
    rendered = [source.frame(i) for i in range(min(frames, len(source)))]
    tracker = build_tracker("edgeis", intrinsics=source.intrinsics)
    assert isinstance(tracker, VoMaskTracker)
    predict_ms: list[float] = []
    cpu_ms: list[float] = []
    update_ms: list[float] = []
    stages: dict[str, list[float]] = {name: [] for name in STAGES}
    for frame in rendered:
        tracker.vo.clock.take()
        started, cpu = time.perf_counter(), time.thread_time()
        tracker.predict(frame.index, frame.image)
        predict_ms.append((time.perf_counter() - started) * 1e3)
        cpu_ms.append((time.thread_time() - cpu) * 1e3)
        split = tracker.vo.clock.take()
        for name in STAGES:
            stages[name].append(split.get(name, 0.0))
        if frame.index % interval == 0 and frame.truth is not None:
            started = time.perf_counter()
            tracker.update(frame.index, frame.image, edge_masks(frame.truth, frame.index))
            update_ms.append((time.perf_counter() - started) * 1e3)
    return {"predict": predict_ms, "cpu": cpu_ms, "stages": stages, "update": update_ms}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--source", default="synthetic:medium:seed=0")
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--interval", type=int, default=10)
    parser.add_argument("--core", type=int, help="CPU core to pin to (default: the last)")
    args = parser.parse_args()
    cores = sorted(os.sched_getaffinity(0))
    core = cores[-1] if args.core is None else args.core
    os.sched_setaffinity(0, {core})
    cv2.setNumThreads(1)
    result = run_benchmark(args.source, args.frames, args.interval)
    predict = np.array(result["predict"])
    median, p95 = float(np.median(predict)), float(np.percentile(predict, 95))
    print(
        f"edgeis tracker, {args.source}, {len(predict)} frames, interval {args.interval}, "
        f"core {core}"
    )
    print(
        f"predict  median {median:6.1f} ms ({median / BUDGET_MEDIAN_MS:4.2f} x budget "
        f"{BUDGET_MEDIAN_MS:.0f})  p95 {p95:6.1f} ms ({p95 / BUDGET_P95_MS:4.2f} x budget "
        f"{BUDGET_P95_MS:.0f})"
    )
    cpu = np.array(result["cpu"])
    print(
        f"predict  CPU median {np.median(cpu):6.1f} ms  p95 {np.percentile(cpu, 95):6.1f} ms "
        "(this thread's CPU time: what the wall time would be on an idle core)"
    )
    stages = result["stages"]
    assert isinstance(stages, dict)
    for name in STAGES:
        values = np.array(stages[name])
        print(
            f"  {name:<9} median {np.median(values):6.1f} ms  mean {values.mean():6.1f} ms  "
            f"p95 {np.percentile(values, 95):6.1f} ms"
        )
    update = np.array(result["update"])
    if len(update):
        print(f"update   median {np.median(update):6.1f} ms (once per edge result)")


if __name__ == "__main__":
    main()
