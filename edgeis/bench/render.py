"""Benchmark: synthetic frame rendering time on one CPU core, per preset.

    python -m edgeis.bench.render [--frames N] [--motion medium] [--seed 0] [--repeat K]

Pins the process to one core (where the OS allows), sets OpenCV to one thread, renders N frames
spread over each preset's sequence (``SyntheticSource.frame``: image plus all ground truth) and
prints the median, 90th percentile and worst wall time per frame in ms, the median CPU time of
the rendering thread (the same as wall time on an idle machine; lower when other processes
share the core) and the median as a share of the 20 ms budget. On a shared machine, use
``--repeat`` to keep the least disturbed of several passes. Scene generation (textures) is
timed separately; it happens once per source.
"""

from __future__ import annotations

import argparse
import os
import time

import cv2
import numpy as np

from edgeis.datasets.synthetic import PRESETS, SyntheticSource

BUDGET_MS = 20.0


def pin_to_one_core() -> str:
    """Restrict this process to one CPU; returns a description of what was done."""
    cv2.setNumThreads(1)
    if hasattr(os, "sched_setaffinity"):
        core = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {core})
        return f"pinned to CPU {core}, cv2 threads 1"
    return "cv2 threads 1 (CPU affinity not supported here)"


def time_preset(
    preset: str, *, frames: int, motion: str, seed: int, repeat: int = 1
) -> dict[str, float]:
    """Setup seconds and per-frame ms statistics for one preset; with ``repeat`` > 1, the pass
    with the lowest median (the least disturbed by other processes)."""
    t0 = time.perf_counter()
    source = SyntheticSource(preset, seed=seed, motion=motion)
    setup_s = time.perf_counter() - t0
    indices = np.linspace(0, len(source) - 1, frames).round().astype(int)
    for i in indices[:5]:  # warm caches and lazily built tables
        source.frame(int(i))
    passes = []
    for _ in range(repeat):
        wall, cpu = [], []
        for i in indices:
            t, c = time.perf_counter(), time.thread_time()
            source.frame(int(i))
            cpu.append((time.thread_time() - c) * 1e3)
            wall.append((time.perf_counter() - t) * 1e3)
        passes.append((np.array(wall), np.array(cpu)))
    ms, cpu_ms = min(passes, key=lambda p: float(np.median(p[0])))
    return {
        "setup_s": setup_s,
        "median_ms": float(np.median(ms)),
        "p90_ms": float(np.percentile(ms, 90)),
        "max_ms": float(ms.max()),
        "cpu_median_ms": float(np.median(cpu_ms)),
        "objects": float(len(source.scene.objects)),
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=150, help="frames timed per preset")
    parser.add_argument("--motion", default="medium", choices=["slow", "medium", "fast"])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeat", type=int, default=1, help="passes; the least disturbed wins")
    args = parser.parse_args(argv)
    print(
        f"synthetic rendering, 640x480, {pin_to_one_core()}, {args.frames} frames per preset, "
        f"best of {args.repeat} pass(es)"
    )
    print(
        f"{'preset':8} {'objects':>7} {'setup s':>8} {'median ms':>10} {'p90 ms':>8} "
        f"{'max ms':>8} {'cpu median ms':>14} {'median/budget':>14}"
    )
    for preset in PRESETS:
        r = time_preset(
            preset, frames=args.frames, motion=args.motion, seed=args.seed, repeat=args.repeat
        )
        print(
            f"{preset:8} {r['objects']:7.0f} {r['setup_s']:8.2f} {r['median_ms']:10.2f} "
            f"{r['p90_ms']:8.2f} {r['max_ms']:8.2f} {r['cpu_median_ms']:14.2f} "
            f"{r['median_ms'] / BUDGET_MS:14.2f}"
        )


if __name__ == "__main__":
    main()
