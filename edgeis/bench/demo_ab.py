"""Benchmark: the live demo with the accelerated model against the stock one, runs alternating.

Each run is a whole ``edgeis demo`` (the real server daemon and device processes over zenoh on
loopback), with ``--accelerate`` or ``--no-accelerate``; the two alternate, and which goes first
alternates from pair to pair, so a drift of the machine's speed falls on both. Per run: the mean
over devices of their mean IoU, and the median over devices of the server's model time per
request (``server_model_ms_p50``); per variant, the median over its runs. The model-time ratio
is the median over pairs of the accelerated run's time over the stock run's beside it: the
machine's speed drifts between pairs by more than the two variants differ, and a ratio within
a pair cancels the drift.

    python -m edgeis.bench.demo_ab [--pairs 3 --clients 2 --seconds 30 --json F]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from edgeis.provenance import provenance

PROGRAM = "python -m edgeis.bench.demo_ab"
VARIANTS = {True: "accelerated", False: "stock"}


def run_demo(accelerate: bool, clients: int, seconds: float, out: Path) -> dict:
    """One ``edgeis demo`` run; its JSON document. RuntimeError naming the run if it fails."""
    command = [
        sys.executable, "-m", "edgeis.cli", "demo", "--clients", str(clients),
        "--seconds", str(seconds), "--quiet", "--json", str(out),
        "--accelerate" if accelerate else "--no-accelerate",
    ]  # fmt: skip
    done = subprocess.run(command, capture_output=True, text=True, check=False)
    if done.returncode != 0 or not out.is_file():
        last = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"edgeis demo ({VARIANTS[accelerate]}) failed: {last}")
    return json.loads(out.read_text())


def run_summary(document: dict, accelerate: bool, index: int) -> dict:
    """One run's figures: mean IoU over its devices, median of their model-time medians."""
    clients = document["clients"]
    model_ms = [c["server_model_ms_p50"] for c in clients if c["server_model_ms_p50"] is not None]
    ious = [c["mean_iou"] for c in clients if c["mean_iou"] is not None]
    return {
        "variant": VARIANTS[accelerate],
        "run": index,
        "mean_iou": statistics.mean(ious) if ious else None,
        "model_ms_p50": statistics.median(model_ms) if model_ms else None,
        "offloads_answered": sum(c["offloads_answered"] for c in clients),
        "clients": clients,
    }


def summarise(runs: list[dict]) -> dict:
    """Per variant the medians over its runs; each pair's accelerated-over-stock model-time
    ratio and their median."""
    summary: dict = {}
    for name in VARIANTS.values():
        mine = [r for r in runs if r["variant"] == name]
        ious = [r["mean_iou"] for r in mine if r["mean_iou"] is not None]
        model = [r["model_ms_p50"] for r in mine if r["model_ms_p50"] is not None]
        summary[name] = {
            "runs": len(mine),
            "mean_iou": statistics.median(ious) if ious else None,
            "model_ms_p50": statistics.median(model) if model else None,
        }
    ratios = []
    for index in sorted({r["run"] for r in runs}):
        pair = {r["variant"]: r["model_ms_p50"] for r in runs if r["run"] == index}
        if pair.get("accelerated") and pair.get("stock"):
            ratios.append(pair["accelerated"] / pair["stock"])
    summary["pair_ratios"] = ratios
    summary["model_time_ratio"] = statistics.median(ratios) if ratios else None
    return summary


def _shown(value: float | None, digits: int) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog=PROGRAM, description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=3, help="runs of each variant")
    parser.add_argument("--clients", type=int, default=2)
    parser.add_argument("--seconds", type=float, default=30.0, help="each run's length")
    parser.add_argument("--json", type=Path, help="write every run and the summary here")
    args = parser.parse_args(argv)
    if args.pairs < 1 or args.clients < 1 or not args.seconds > 0:
        parser.error("--pairs and --clients must be at least 1 and --seconds above 0")
    interpreter, *module = PROGRAM.split()
    started = provenance([*module, *(sys.argv[1:] if argv is None else argv)], program=interpreter)
    runs = []
    with tempfile.TemporaryDirectory(prefix="edgeis-demo-ab-") as workdir:
        for pair in range(args.pairs):
            order = (True, False) if pair % 2 == 0 else (False, True)
            for accelerate in order:
                out = Path(workdir) / f"{pair}-{VARIANTS[accelerate]}.json"
                try:
                    document = run_demo(accelerate, args.clients, args.seconds, out)
                except RuntimeError as error:
                    print(f"{PROGRAM}: {error}", file=sys.stderr)
                    return 1
                runs.append(run_summary(document, accelerate, pair))
                row = runs[-1]
                print(f"pair {pair} {row['variant']:>11}: mean IoU {_shown(row['mean_iou'], 3)}, "
                      f"model ms p50 {_shown(row['model_ms_p50'], 1)}", flush=True)  # fmt: skip
    summary = summarise(runs)
    for name in VARIANTS.values():
        figures = summary[name]
        print(f"{name:>11}: mean IoU {_shown(figures['mean_iou'], 3)}, model ms p50 "
              f"{_shown(figures['model_ms_p50'], 1)} (median of {figures['runs']})")  # fmt: skip
    print(f"model time, accelerated / stock: {_shown(summary['model_time_ratio'], 3)}")
    if args.json:
        config = {"pairs": args.pairs, "clients": args.clients, "seconds": args.seconds}
        document = {"demo_runs": runs, "summary": summary, "config": config,
                    "provenance": started}  # fmt: skip
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(document, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
