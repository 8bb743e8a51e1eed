"""Benchmark: how often the server's start-up batch calibration picks the same batch limit.

The server's model (the bundled weights, served layout and threads as ``edgeis-server`` runs
them) serves the calibration frames for ``--rounds`` rounds, batch sizes interleaved in each.
The rounds are then cut into consecutive windows of the calibration's length and each window
is decided by the server's rule (``edgeis.server.hardware.choose_batch``: each size against
single calls in the same round, the smallest within the margin of the best), and, as a
reference, cut into windows of two rounds decided by the most frames a second of the median
round (a short calibration without pairing or margin). Counts of the sizes each rule picked,
and every round's figures, go to the JSON.

    python -m edgeis.bench.calibration [--rounds 60 --max-batch N --json F]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from collections import Counter
from pathlib import Path

from edgeis.provenance import provenance
from edgeis.server.config import SegmenterConfig, ServerConfig
from edgeis.server.hardware import (
    CALIBRATION_ROUNDS,
    BatchTimes,
    batch_candidates,
    calibration_run,
    choose_batch,
    measure_batches,
)
from edgeis.server.segmenters import build_segmenter

REFERENCE_ROUNDS = 2
PROGRAM = "python -m edgeis.bench.calibration"


def windows(times: BatchTimes, length: int) -> list[BatchTimes]:
    """``times`` cut into consecutive windows of ``length`` rounds (a shorter tail dropped)."""
    count = len(next(iter(times.rounds.values())))
    return [
        BatchTimes({size: values[k : k + length] for size, values in times.rounds.items()})
        for k in range(0, count - length + 1, length)
    ]


def most_frames_per_s(times: BatchTimes) -> int:
    """The reference rule: the size whose median round serves the most frames a second."""
    fps = times.frames_per_s()
    return max(sorted(fps), key=lambda size: (fps[size], -size))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog=PROGRAM, description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=60)
    parser.add_argument("--max-batch", type=int, default=ServerConfig().max_batch)
    parser.add_argument("--json", type=Path, help="write the counts and every round here")
    args = parser.parse_args(argv)
    interpreter, *module = PROGRAM.split()
    started = provenance([*module, *(sys.argv[1:] if argv is None else argv)], program=interpreter)
    if args.max_batch < 1:
        parser.error(f"--max-batch must be at least 1, got {args.max_batch}")
    sizes = batch_candidates(args.max_batch)
    if args.rounds < max(CALIBRATION_ROUNDS, REFERENCE_ROUNDS):
        parser.error(f"--rounds must be at least {max(CALIBRATION_ROUNDS, REFERENCE_ROUNDS)}")
    segmenter = build_segmenter(SegmenterConfig())
    times = measure_batches(calibration_run(segmenter, max(sizes)), max(sizes), sizes, args.rounds)
    server = Counter(choose_batch(w) for w in windows(times, CALIBRATION_ROUNDS))
    reference = Counter(most_frames_per_s(w) for w in windows(times, REFERENCE_ROUNDS))
    ratios = times.against_single()
    for size, fps in times.frames_per_s().items():
        print(f"batch {size}: {fps:.2f} frames/s median, {ratios[size]:.3f} x single calls "
              f"(rounds {min(times.rounds[size]):.2f}-{max(times.rounds[size]):.2f})")  # fmt: skip
    print(f"all {args.rounds} rounds by the server's rule: batch {choose_batch(times)}")
    for name, rule_rounds, counts in (("server's rule", CALIBRATION_ROUNDS, server),
                                      ("reference", REFERENCE_ROUNDS, reference)):  # fmt: skip
        picked = ", ".join(f"{size}: {counts[size]}" for size in sizes)
        print(f"{name} on windows of {rule_rounds} rounds picked {picked}")
    if args.json:
        result = {
            "rounds": {str(size): list(values) for size, values in times.rounds.items()},
            "frames_per_s": {str(s): v for s, v in times.frames_per_s().items()},
            "against_single": {str(s): v for s, v in ratios.items()},
            "chosen_over_all_rounds": choose_batch(times),
            "server_rule": {"window_rounds": CALIBRATION_ROUNDS,
                            "picked": {str(s): server[s] for s in sizes}},
            "reference_rule": {"window_rounds": REFERENCE_ROUNDS,
                               "picked": {str(s): reference[s] for s in sizes}},
            "median_spread": statistics.median(
                max(v) / min(v) for v in times.rounds.values()
            ),
            "provenance": started,
        }  # fmt: skip
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
