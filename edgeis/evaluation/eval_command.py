"""``edgeis eval``: the compared systems on one dataset and network, simulated or live.

    edgeis eval --systems edgeis,eaar,edgeduet,best-effort --dataset synthetic:medium
                --network wifi-5ghz --mode sim|live [--motion medium] [--edge-profile agx-xavier]
                [--seconds 10] [--seeds 2] [--mobile-profile ms:N] [--send-size auto|model|captured]
                [--tile-qualities H,M,L] [--segmenter oracle|maskrcnn [--weights PATH]]
                --json PATH [--plots DIR]
    edgeis eval --paper DIR [--mode sim] [--seconds 10] [--seeds 1] [--systems ...]
                [--networks wifi-2.4ghz,wifi-5ghz,lte] [--mobile-profile ms:N]
                [--edge-bench PATH | --edge-bench-weights W --edge-bench-frames N]

The runs are ``edgeis.evaluation.runs`` (sim: virtual clock; live: real server and client
processes over zenoh and netem). In sim mode the edge answers with the ground truth, or with
``--segmenter maskrcnn`` runs the server's Mask R-CNN on each frame as the device encoded it.
One JSON row per system: ``{"systems": [{"name", "mean_iou",
"false_rate_05", "false_rate_075", "device_ms_p50", "device_ms_p95", "mask_age_ms_p50",
"mask_age_ms_p95", "offloads", "bytes_up", "bytes_down", "fps", "runs", "iou_histogram",
"resources"}], "config": {...}}``. ``--plots DIR`` draws the figures one evaluation supports
(``edgeis.evaluation.plots``); ``--paper DIR`` runs the whole experiment set of the paper
(``edgeis.evaluation.paper``) and writes every figure and one JSON per experiment.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

from edgeis.evaluation import plots
from edgeis.evaluation.edge_profiles import EdgeProfile, resolve_edge_profile, with_ciia
from edgeis.evaluation.flags import (
    add_device_ms_argument,
    add_segmenter_arguments,
    add_system_arguments,
    device_timing,
    edge_model_from_args,
    systems_from_args,
)
from edgeis.evaluation.paper import PAPER_NETWORKS, PAPER_SYSTEMS, PaperPlan, run_paper
from edgeis.evaluation.progress import Progress
from edgeis.evaluation.runs import (
    EvalConfig,
    eval_document,
    run_one,
    summary_line,
    system_row,
)
from edgeis.evaluation.systems import SystemSpec, resolve_systems

__all__ = ["add_eval_arguments", "config_from_args", "eval_command", "system_row"]

EVAL_SYSTEMS = "edgeis,eaar,edgeduet,best-effort"
EVAL_DEFAULTS = {"dataset": "synthetic:medium", "network": "wifi-5ghz", "motion": "medium"}


def add_eval_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--systems",
        help=f"comma-separated (default {EVAL_SYSTEMS}; --paper: all seven); sim mode also "
        "takes 'bound' and 'bound-all', the ground-truth transfer bounds on edgeis's timing",
    )
    add_system_arguments(parser)
    parser.add_argument(
        "--dataset", help="synthetic:PRESET | davis:ROOT:SEQ (default synthetic:medium)"
    )
    parser.add_argument("--network", help="netem profile (default wifi-5ghz)")
    parser.add_argument("--mode", choices=("sim", "live"), default="sim")
    parser.add_argument(
        "--motion", choices=("slow", "medium", "fast"), help="camera speed (default medium)"
    )
    parser.add_argument(
        "--edge-profile",
        default="agx-xavier",
        help="desktop-gpu | agx-xavier | jetson-tx2 | this-machine | ms:N",
    )
    parser.add_argument(
        "--mobile-profile",
        help="the device's own model time, for mobile-only (a profile name or ms:N); with "
        "--paper it adds mobile-only to the systems",
    )
    parser.add_argument(
        "--ciia", default="paper",
        help="accelerated share of the model time: 'paper' (0.52, Fig. 14), 'bench:PATH' "
        "(the +pruning / vanilla ratio a bench edge JSON measured) or a share in (0, 1]",
    )  # fmt: skip
    parser.add_argument("--seconds", type=float, default=10.0, help="per run (s)")
    parser.add_argument("--seeds", type=int, default=1, help="synthetic scenes per system")
    add_device_ms_argument(parser)
    add_segmenter_arguments(parser)
    parser.add_argument("--json", type=Path, help="write the results here")
    parser.add_argument("--plots", type=Path, help="write the figures (PNG) into this folder")
    paper = parser.add_argument_group("the paper's experiment set (--paper)")
    paper.add_argument(
        "--paper", type=Path, metavar="DIR", help="run Figs. 9-16 and write them into DIR"
    )
    paper.add_argument("--networks", help=f"Figs. 10 and 16 (default {','.join(PAPER_NETWORKS)})")
    paper.add_argument("--edge-bench", type=Path, help="Fig. 14 from this bench edge JSON")
    paper.add_argument("--edge-bench-weights", default="default", help="else bench these")
    paper.add_argument("--edge-bench-frames", type=int, default=4, help="frames to bench")


def _edge(args: argparse.Namespace) -> EdgeProfile:
    """The ``--edge-profile`` with the ``--ciia`` factor."""
    return with_ciia(resolve_edge_profile(args.edge_profile), args.ciia)


def _mobile(args: argparse.Namespace, systems: Sequence[SystemSpec]) -> EdgeProfile | None:
    """The ``--mobile-profile``; ValueError when an on-device system needs one and it is missing."""
    if args.mobile_profile is not None:
        return resolve_edge_profile(args.mobile_profile)
    on_device = [s.name for s in systems if s.on_device]
    if on_device:
        raise ValueError(
            f"{', '.join(on_device)} run the model on the device: give --mobile-profile"
        )
    return None


def _check_counts(args: argparse.Namespace) -> None:
    if args.seconds <= 0 or args.seeds < 1:
        raise ValueError(
            f"--seconds must be > 0 and --seeds >= 1, got {args.seconds} and {args.seeds}"
        )


def config_from_args(args: argparse.Namespace) -> EvalConfig:
    """The single evaluation the flags describe (without ``--paper``)."""
    _check_counts(args)
    chosen = {k: getattr(args, k) or default for k, default in EVAL_DEFAULTS.items()}
    systems = tuple(resolve_systems(args.systems or EVAL_SYSTEMS))
    systems = tuple(systems_from_args(systems, args))
    return EvalConfig(
        systems=systems, mode=args.mode,
        edge=_edge(args), seconds=args.seconds, seeds=args.seeds,
        timing=device_timing(args.device_ms), mobile=_mobile(args, systems),
        model=edge_model_from_args(args), **chosen,
    )  # fmt: skip


def plan_from_args(args: argparse.Namespace) -> PaperPlan:
    """The ``--paper`` plan the flags describe."""
    _check_counts(args)
    clashing = [f"--{k}" for k in ("dataset", "json", "plots") if getattr(args, k) is not None]
    if clashing:
        raise ValueError(f"--paper writes its own datasets, JSON and plots; drop {clashing}")
    if args.send_size is not None or args.tile_qualities is not None:
        raise ValueError("--paper runs each system as it is; drop --send-size and --tile-qualities")
    if edge_model_from_args(args) is not None:
        raise ValueError("--paper runs the oracle edge; drop --segmenter")
    default = (*PAPER_SYSTEMS, "mobile-only") if args.mobile_profile else PAPER_SYSTEMS
    systems = tuple(s.strip() for s in (args.systems or ",".join(default)).split(","))
    mobile = _mobile(args, resolve_systems(",".join(systems)))  # unknown names: ValueError
    networks = tuple(n.strip() for n in (args.networks or ",".join(PAPER_NETWORKS)).split(","))
    return PaperPlan(
        mode=args.mode, edge=_edge(args), seconds=args.seconds,
        seeds=args.seeds, timing=device_timing(args.device_ms), mobile=mobile, systems=systems,
        networks=networks,
        network=args.network or EVAL_DEFAULTS["network"],
        motion=args.motion or EVAL_DEFAULTS["motion"], edge_bench=args.edge_bench,
        edge_bench_weights=args.edge_bench_weights, edge_bench_frames=args.edge_bench_frames,
    )  # fmt: skip


def run_eval(config: EvalConfig, progress: Progress) -> dict[str, object]:
    """Every run of every system of ``config``; the eval JSON."""
    rows = []
    with tempfile.TemporaryDirectory(prefix="edgeis-eval-") as workdir:
        for system in config.systems:
            reports = []
            for seed in range(len(config.sources())):
                progress.start(f"{system.name} run {seed + 1}/{len(config.sources())}")
                reports.append(run_one(config, system, seed, Path(workdir)))
                progress.done()
            rows.append(system_row(system.name, reports))
            print(summary_line(rows[-1]), flush=True)
    return eval_document(config, rows)


def eval_command(args: argparse.Namespace) -> int:
    """``edgeis eval``: one evaluation (print, JSON, plots) or, with ``--paper``, the set."""
    if args.paper is not None:
        problems = run_paper(plan_from_args(args), args.paper)
        for problem in problems:
            print(f"edgeis eval --paper: {problem}", file=sys.stderr)
        print(f"figures and JSON in {args.paper}", file=sys.stderr)
        return 1 if problems else 0
    if args.networks is not None or args.edge_bench is not None:
        raise ValueError("--networks and --edge-bench belong to --paper")
    config = config_from_args(args)
    if args.plots is not None:
        plots.require_matplotlib()  # before the runs, not after
    if args.json is not None:  # its folder too: a long run is not lost to a missing one
        args.json.parent.mkdir(parents=True, exist_ok=True)
    document = run_eval(config, Progress(len(config.systems) * len(config.sources())))
    if args.json is not None:
        args.json.write_text(json.dumps(document, indent=2) + "\n")
    if args.plots is not None:
        written, skipped = plots.eval_figures(document, args.plots)
        for note in skipped:
            print(f"edgeis eval --plots: skipped {note}", file=sys.stderr)
        print(f"{len(written)} figures in {args.plots}", file=sys.stderr)
    return 0
