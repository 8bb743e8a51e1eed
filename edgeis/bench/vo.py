"""Benchmark: per-frame time of the ``edgeis`` mask tracker at 640 x 480 on one core.

    python -m edgeis.bench.vo [--source synthetic:medium:seed=0] [--frames 100]
        [--interval 10] [--core N] [--json PATH]

``--source davis:<root>`` runs every DAVIS clip under the root in turn (as ``edgeis
transfer-eval --dataset`` expands it), prints a line per clip and then the same figures over all
their frames pooled.

Frames are rendered first; then the tracker runs as in ``edgeis transfer-eval`` (ground-truth
masks every ``interval`` frames, delivered at once) pinned to one CPU core with OpenCV on one
thread. After each frame's ``predict`` the same core runs one full-frame DIS optical flow call
(preset medium, previous to current grey frame): the dense-flow yardstick, timed interleaved with
the tracker so that both see the same machine load, and the tracker's cost is printed as a ratio
to it (absolute times differ by 2 x between machines; the ratio much less). Prints the median and
p95 of ``predict`` (the per-frame cost the device pays; wall time, and the thread's CPU time,
which a shared machine inflates less) and the median of each stage:
features (LK tracking, corner top-up), pose (PnP, initialisation, triangulation), objects
(matching each object's tracks, its motion and depths), masks (contour projection, 2D warps and
flow, occlusion, labelling). ``update`` (an edge result arriving, every ``interval`` frames) is
timed apart.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from edgeis.client.trackers import build_tracker
from edgeis.client.transfer.tracker import VoMaskTracker
from edgeis.datasets import open_source
from edgeis.evaluation.transfer_eval import edge_masks, expand_datasets
from edgeis.provenance import KEY, provenance

PROGRAM = "python -m edgeis.bench.vo"
STAGES = ("features", "pose", "objects", "masks")
# Budget as a share of one full-frame DIS-medium call timed in the same run: median, p95.
BUDGET_MEDIAN_RATIO, BUDGET_P95_RATIO = 0.5, 1.0


def run_benchmark(source_spec: str, frames: int, interval: int) -> dict[str, object]:
    """Per-frame ``predict`` wall ms and CPU ms of this thread (lists), per-stage wall ms (dict
    of lists), ``update`` wall ms (list), and the wall ms of one full-frame DIS-medium call on
    each frame after the first (list, ``dis_medium``) and its CPU ms (``dis_medium_cpu``)."""
    source = open_source(source_spec)
    rendered = [source.frame(i) for i in range(min(frames, len(source)))]
    tracker = build_tracker("edgeis", intrinsics=source.intrinsics)
    assert isinstance(tracker, VoMaskTracker)
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    predict_ms: list[float] = []
    cpu_ms: list[float] = []
    update_ms: list[float] = []
    dis_ms: list[float] = []
    dis_cpu_ms: list[float] = []
    stages: dict[str, list[float]] = {name: [] for name in STAGES}
    previous: np.ndarray | None = None
    for frame in rendered:
        tracker.vo.clock.take()
        started, cpu = time.perf_counter(), time.thread_time()
        tracker.predict(frame.index, frame.image)
        predict_ms.append((time.perf_counter() - started) * 1e3)
        cpu_ms.append((time.thread_time() - cpu) * 1e3)
        split = tracker.vo.clock.take()
        gray = cv2.cvtColor(frame.image, cv2.COLOR_BGR2GRAY)
        if previous is not None:
            started, cpu = time.perf_counter(), time.thread_time()
            dis.calc(previous, gray, None)
            dis_ms.append((time.perf_counter() - started) * 1e3)
            dis_cpu_ms.append((time.thread_time() - cpu) * 1e3)
        previous = gray
        for name in STAGES:
            stages[name].append(split.get(name, 0.0))
        if frame.index % interval == 0 and frame.truth is not None:
            started = time.perf_counter()
            tracker.update(frame.index, frame.image, edge_masks(frame.truth, frame.index))
            update_ms.append((time.perf_counter() - started) * 1e3)
    return {
        "predict": predict_ms, "cpu": cpu_ms, "stages": stages, "update": update_ms,
        "dis_medium": dis_ms, "dis_medium_cpu": dis_cpu_ms,
    }  # fmt: skip


def summarise(result: dict[str, object]) -> dict[str, float]:
    """Medians and p95s (ms) of ``run_benchmark``'s ``result``, and the tracker's cost as a ratio
    to the median full-frame DIS-medium call of the same run (nan without one), in wall time and
    in this thread's CPU time (``cpu_`` keys: less moved by other processes on the core)."""
    out: dict[str, float] = {}
    for prefix, tracker_key, dis_key in (("", "predict", "dis_medium"),
                                         ("cpu_", "cpu", "dis_medium_cpu")):  # fmt: skip
        predict = np.asarray(result[tracker_key], float)
        dis = np.asarray(result[dis_key], float)
        dis_median = float(np.median(dis)) if len(dis) else float("nan")
        median, p95 = float(np.median(predict)), float(np.percentile(predict, 95))
        out |= {
            f"{prefix}predict_median_ms": median,
            f"{prefix}predict_p95_ms": p95,
            f"{prefix}dis_medium_median_ms": dis_median,
            f"{prefix}median_ratio": median / dis_median,
            f"{prefix}p95_ratio": p95 / dis_median,
        }
    return out


def pooled(results: list[dict[str, object]]) -> dict[str, object]:
    """``run_benchmark`` results of several sources as one: every list concatenated."""
    out: dict[str, object] = {}
    for key in ("predict", "cpu", "update", "dis_medium", "dis_medium_cpu"):
        out[key] = [v for r in results for v in r[key]]  # type: ignore[attr-defined]
    out["stages"] = {
        name: [v for r in results for v in r["stages"][name]]  # type: ignore[index]
        for name in STAGES
    }
    return out


def _ratios_line(label: str, summary: dict[str, float]) -> str:
    return (
        f"{label}: predict median {summary['predict_median_ms']:6.1f} ms p95 "
        f"{summary['predict_p95_ms']:6.1f} ms; / DIS medium ({summary['dis_medium_median_ms']:.1f}"
        f" ms): median {summary['median_ratio']:4.2f} x, p95 {summary['p95_ratio']:4.2f} x; in "
        f"CPU time {summary['cpu_median_ratio']:4.2f} x, {summary['cpu_p95_ratio']:4.2f} x"
    )


def main() -> None:
    parser = argparse.ArgumentParser(prog=PROGRAM, description=__doc__.split("\n")[0])
    parser.add_argument("--source", default="synthetic:medium:seed=0")
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--interval", type=int, default=10)
    parser.add_argument("--core", type=int, help="CPU core to pin to (default: the last)")
    parser.add_argument("--json", type=Path, help="write the timings and the summary here")
    args = parser.parse_args()
    cores = sorted(os.sched_getaffinity(0))
    core = cores[-1] if args.core is None else args.core
    os.sched_setaffinity(0, {core})
    cv2.setNumThreads(1)
    # The command, the CPU, the one core it runs on and the load as it starts.
    interpreter, *module = PROGRAM.split()
    started = provenance([*module, *sys.argv[1:]], program=interpreter)
    if args.frames < 2:
        parser.error("--frames must be at least 2 (the DIS yardstick runs between two frames)")
    try:
        sources = expand_datasets(args.source)
    except ValueError as error:
        parser.error(str(error))
    runs = []
    for spec in sources:
        try:
            runs.append(run_benchmark(spec, args.frames, args.interval))
        except (ValueError, OSError) as error:  # a source that does not open
            parser.error(f"{spec}: {error}")
        if len(sources) > 1:
            print(_ratios_line(spec, summarise(runs[-1])), flush=True)
    result = runs[0] if len(runs) == 1 else pooled(runs)
    summary = summarise(result)
    print(
        f"edgeis tracker, {args.source}, {len(result['predict'])} frames"
        f"{f' of {len(sources)} sources' if len(sources) > 1 else ''}, "
        f"interval {args.interval}, core {core}"
    )
    print(
        f"predict  median {summary['predict_median_ms']:6.1f} ms  "
        f"p95 {summary['predict_p95_ms']:6.1f} ms"
    )
    print(
        f"DIS medium, full frame: median {summary['dis_medium_median_ms']:6.1f} ms a call; "
        f"predict / DIS: median {summary['median_ratio']:4.2f} x (budget "
        f"{BUDGET_MEDIAN_RATIO:.1f}), p95 {summary['p95_ratio']:4.2f} x (budget "
        f"{BUDGET_P95_RATIO:.1f})"
    )
    print(
        f"predict  CPU median {summary['cpu_predict_median_ms']:6.1f} ms  "
        f"p95 {summary['cpu_predict_p95_ms']:6.1f} ms (this thread's CPU time: what the wall "
        f"time would be on an idle core); DIS medium CPU median "
        f"{summary['cpu_dis_medium_median_ms']:6.1f} ms; predict / DIS in CPU time: median "
        f"{summary['cpu_median_ratio']:4.2f} x, p95 {summary['cpu_p95_ratio']:4.2f} x"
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
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        record = {
            "source": args.source, "core": core, **result, "summary": summary,
            "budget": {"median_ratio": BUDGET_MEDIAN_RATIO, "p95_ratio": BUDGET_P95_RATIO},
        }  # fmt: skip
        if len(sources) > 1:
            record["sources"] = [
                {"source": spec, "summary": summarise(run)}
                for spec, run in zip(sources, runs, strict=True)
            ]
        record[KEY] = started
        args.json.write_text(json.dumps(record))


if __name__ == "__main__":
    main()
