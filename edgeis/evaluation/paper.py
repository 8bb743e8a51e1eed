"""``edgeis eval --paper DIR``: the paper's experiment set (Section VI, Figs. 9-16) in one go.

Each experiment is a list of eval cells (one ``EvalConfig`` per condition: network, camera
speed, scene) over some systems; a run is one (system, dataset, network, motion, seed), and a
run that several figures need (the ``edgeis`` run on synthetic medium over wifi-5ghz feeds
Figs. 9-13, 15 and 16) is run once. Writes into DIR, per experiment, ``figNN_<name>.json``
(``{"figure", "title", "documents": [eval JSON, ...]}``; Fig. 14: the edge bench's JSON) and
``figNN_<name>.png``.

============  ==============================================  =================================
figure        cells (conditions)                              systems
============  ==============================================  =================================
9  IoU CDF    medium, ``network``, ``motion``                 ``systems``
10 networks   medium, each of ``networks``                    ``systems``
11 latency    as Fig. 9                                       ``systems``
12 speed      medium, ``network``, each of ``motions``        ``condition_systems``
13 scenes     each of ``presets``, ``network``                ``condition_systems``
14 model      ``edgeis bench edge --json`` (given or run)     -
15 resources  as Fig. 9                                       ``edgeis``
16 ablation   medium, each of ``networks``                    ``ABLATION_SYSTEMS``
============  ==============================================  =================================
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, TextIO

from edgeis.client.report import ClientReport
from edgeis.evaluation import plots
from edgeis.evaluation.edge_profiles import EdgeProfile
from edgeis.evaluation.progress import Progress
from edgeis.evaluation.runs import EvalConfig, eval_document, run_one, summary_line, system_row
from edgeis.evaluation.sim import DeviceTiming
from edgeis.evaluation.systems import SYSTEMS, SystemSpec, resolve_systems

PAPER_SYSTEMS = (
    "edgeis", "eaar", "edgeduet", "best-effort", "edgeis-no-mamt", "edgeis-no-ciia",
    "edgeis-no-cfrs",
)  # fmt: skip
PAPER_NETWORKS = ("wifi-2.4ghz", "wifi-5ghz", "lte")
PAPER_MOTIONS = ("slow", "medium", "fast")
PAPER_PRESETS = ("easy", "medium", "hard")

RunKey = tuple[str, str, str, str, int]  # system, dataset, network, motion, seed


@dataclass(frozen=True, kw_only=True)
class PaperPlan:
    """What ``--paper`` runs. Figs. 9, 11, 12, 13 and 15 use ``network``, ``preset`` and
    ``motion`` except where they vary one of them. seconds: per run, s."""

    mode: str
    edge: EdgeProfile
    seconds: float
    seeds: int
    timing: DeviceTiming
    mobile: EdgeProfile | None = None
    systems: tuple[str, ...] = PAPER_SYSTEMS
    condition_systems: tuple[str, ...] = ("edgeis",)
    networks: tuple[str, ...] = PAPER_NETWORKS
    network: str = "wifi-5ghz"
    preset: str = "medium"
    presets: tuple[str, ...] = PAPER_PRESETS
    motion: str = "medium"
    motions: tuple[str, ...] = PAPER_MOTIONS
    edge_bench: Path | None = None
    edge_bench_weights: str = "default"
    edge_bench_frames: int = 4


@dataclass(frozen=True)
class Experiment:
    """One figure: its file stem, title and cells (one eval document each)."""

    stem: str
    title: str
    cells: tuple[EvalConfig, ...] = field(default=())


def _cell(plan: PaperPlan, systems: Sequence[str], **changes: str) -> EvalConfig:
    base = EvalConfig(
        systems=tuple(resolve_systems(",".join(systems))), dataset=f"synthetic:{plan.preset}",
        network=plan.network, mode=plan.mode, motion=plan.motion, edge=plan.edge,
        seconds=plan.seconds, seeds=plan.seeds, timing=plan.timing, mobile=plan.mobile,
    )  # fmt: skip
    return replace(base, **changes)


def experiments(plan: PaperPlan) -> list[Experiment]:
    """The eval experiments of ``plan`` (all figures but 14), in figure order."""
    main = _cell(plan, plan.systems)
    by_network = tuple(_cell(plan, plan.systems, network=n) for n in plan.networks)
    speeds = tuple(_cell(plan, plan.condition_systems, motion=m) for m in plan.motions)
    scenes = tuple(
        _cell(plan, plan.condition_systems, dataset=f"synthetic:{p}") for p in plan.presets
    )
    ablation = tuple(_cell(plan, plots.ABLATION_SYSTEMS, network=n) for n in plan.networks)
    return [
        Experiment("fig09_iou_cdf", "Fig. 9. Overall Performance Comparison", (main,)),
        Experiment("fig10_networks", "Fig. 10. Performance with Network Conditions", by_network),
        Experiment("fig11_latency_accuracy", "Fig. 11. Overall Latency Comparison", (main,)),
        Experiment("fig12_camera_speed", "Fig. 12. Impact of Movement Speeds", speeds),
        Experiment("fig13_scenes", "Fig. 13. Impact of Scene Complexities", scenes),
        Experiment("fig15_resources", "Fig. 15. CPU and Memory Usages on Device", (main,)),
        Experiment("fig16_ablation", "Fig. 16. Effectiveness of each Component", ablation),
    ]


def run_key(cell: EvalConfig, system: SystemSpec, seed: int) -> RunKey:
    """What identifies a run across figures."""
    return (system.name, cell.dataset, cell.network, cell.motion, seed)


def unique_runs(plan_experiments: Sequence[Experiment]) -> list[tuple[EvalConfig, SystemSpec, int]]:
    """Every distinct run the experiments need, first-needed first."""
    seen: dict[RunKey, tuple[EvalConfig, SystemSpec, int]] = {}
    for experiment in plan_experiments:
        for cell in experiment.cells:
            for system in cell.systems:
                for seed in range(len(cell.sources())):
                    seen.setdefault(run_key(cell, system, seed), (cell, system, seed))
    return list(seen.values())


RunFunction = Callable[[EvalConfig, SystemSpec, int, Path], ClientReport]


def run_all(
    runs: Sequence[tuple[EvalConfig, SystemSpec, int]],
    workdir: Path,
    progress: Progress,
    run: RunFunction = run_one,
) -> dict[RunKey, ClientReport]:
    """Each run once, its report by key."""
    reports: dict[RunKey, ClientReport] = {}
    for cell, system, seed in runs:
        progress.start(
            f"{system.name} {cell.dataset.removeprefix('synthetic:')} {cell.network} "
            f"motion={cell.motion} seed={seed}"
        )
        report = run(cell, system, seed, workdir)
        reports[run_key(cell, system, seed)] = report
        progress.done(f"IoU {report.mean_iou:.3f}")
    return reports


def cell_document(cell: EvalConfig, reports: dict[RunKey, ClientReport]) -> dict[str, Any]:
    """The eval JSON of one cell, from the reports of its runs."""
    rows = [
        system_row(s.name, [reports[run_key(cell, s, n)] for n in range(len(cell.sources()))])
        for s in cell.systems
    ]
    return eval_document(cell, rows)


def edge_bench_result(plan: PaperPlan, workdir: Path) -> dict[str, Any]:
    """The ``edgeis bench edge --json`` result: read from ``plan.edge_bench`` or run now
    (``plan.edge_bench_frames`` frames, ``plan.edge_bench_weights``). OSError when it fails."""
    path = plan.edge_bench
    if path is None:
        path = workdir / "edge_bench.json"
        command = [
            sys.executable, "-m", "edgeis.cli", "bench", "edge", "--weights",
            plan.edge_bench_weights, "--frames", str(plan.edge_bench_frames), "--json", str(path),
        ]  # fmt: skip
        done = subprocess.run(command, capture_output=True, text=True, check=False)
        if done.returncode != 0:
            tail = done.stderr.strip().splitlines()[-1:] or ["(no output)"]
            raise OSError(
                f"edgeis bench edge failed (exit {done.returncode}): {tail[0]}; "
                "pass --edge-bench PATH or --edge-bench-weights"
            )
    return json.loads(Path(path).read_text())


def _draw(stem: str, documents: list[dict[str, Any]], path: Path) -> Path:
    draw: dict[str, Callable[[], Path]] = {
        "fig09_iou_cdf": lambda: plots.plot_iou_cdf(documents[0], path),
        "fig10_networks": lambda: plots.plot_false_rate_by_network(documents, path),
        "fig11_latency_accuracy": lambda: plots.plot_latency_accuracy(documents[0], path),
        "fig12_camera_speed": lambda: plots.plot_camera_speed(documents, path),
        "fig13_scenes": lambda: plots.plot_scene_difficulty(documents, path),
        "fig15_resources": lambda: plots.plot_resources(documents[0], path, system="edgeis"),
        "fig16_ablation": lambda: plots.plot_ablation(documents, path),
    }
    return draw[stem]()


def run_paper(
    plan: PaperPlan,
    directory: Path,
    *,
    stream: TextIO | None = None,
    run: RunFunction = run_one,
) -> list[str]:
    """Run ``plan`` and write every figure and experiment JSON into ``directory``; the problems
    met (a figure that could not be made), [] when everything was written. Progress goes to
    ``stream`` (default stderr); ``run`` runs one (cell, system, seed)."""
    plots.require_matplotlib()
    for name in (*plan.systems, *plan.condition_systems):
        if name not in SYSTEMS:
            raise ValueError(f"unknown system {name!r}; known: {sorted(SYSTEMS)}")
    if "edgeis" not in plan.systems:
        raise ValueError("--paper needs the edgeis system (Fig. 15 plots it)")
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    plan_experiments = experiments(plan)
    runs = unique_runs(plan_experiments)
    problems: list[str] = []
    with tempfile.TemporaryDirectory(prefix="edgeis-paper-") as workdir:
        try:  # first: it is short, and a missing model shows before the long runs
            bench = edge_bench_result(plan, Path(workdir))
            _write_json(directory / "fig14_inference_breakdown.json", bench)
            plots.plot_inference_breakdown(bench, directory / "fig14_inference_breakdown.png")
        except (OSError, ValueError) as error:  # PlotError and a malformed JSON included
            problems.append(f"fig14_inference_breakdown: {error}")
            print(f"edgeis eval --paper: {problems[-1]}", file=stream or sys.stderr, flush=True)
        progress = Progress(len(runs), stream=stream)
        reports = run_all(runs, Path(workdir), progress, run)
        for experiment in plan_experiments:
            documents = [cell_document(cell, reports) for cell in experiment.cells]
            _write_json(directory / f"{experiment.stem}.json", {
                "figure": experiment.stem, "title": experiment.title, "documents": documents,
            })  # fmt: skip
            try:
                _draw(experiment.stem, documents, directory / f"{experiment.stem}.png")
            except plots.PlotError as error:
                problems.append(f"{experiment.stem}: {error}")
        for row in cell_document(plan_experiments[0].cells[0], reports)["systems"]:
            print(summary_line(row), flush=True)
    return problems


def _write_json(path: Path, data: object) -> None:
    path.write_text(json.dumps(data, indent=2) + "\n")
