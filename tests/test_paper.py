"""``edgeis eval --paper``: the experiment set, runs shared between figures, every figure and
JSON written, and the progress output."""

from __future__ import annotations

import io
import json
from collections import Counter

import cv2
import pytest

from edgeis.cli import main
from edgeis.client.report import ClientRecorder, VirtualSampler
from edgeis.evaluation.edge_profiles import resolve_edge_profile
from edgeis.evaluation.paper import PaperPlan, experiments, run_key, run_paper, unique_runs
from edgeis.evaluation.plots import read_plot_data
from edgeis.evaluation.progress import Progress, format_duration
from edgeis.evaluation.sim import DeviceTiming
from edgeis.scoring import FrameScore

FIGURES = (
    "fig09_iou_cdf", "fig10_networks", "fig11_latency_accuracy", "fig12_camera_speed",
    "fig13_scenes", "fig14_inference_breakdown", "fig15_resources", "fig16_ablation",
)  # fmt: skip
BENCH = {
    "variants": [
        {"name": "vanilla", "rpn_ms": 14.0, "heads_ms": 67.0, "total_ms": 182.0},
        {"name": "+pruning", "rpn_ms": 14.0, "heads_ms": 21.0, "total_ms": 82.0},
    ],
    "device": "test",
}


def _plan(tmp_path, **changes) -> PaperPlan:
    bench = tmp_path / "bench.json"
    bench.write_text(json.dumps(BENCH))
    values = dict(
        mode="sim", edge=resolve_edge_profile("agx-xavier"), seconds=2.0, seeds=1,
        timing=DeviceTiming(measured=False), edge_bench=bench,
    )  # fmt: skip
    values.update(changes)
    return PaperPlan(**values)


def test_the_default_plan_runs_each_distinct_run_once(tmp_path):
    plan = _plan(tmp_path, seeds=2)
    runs = unique_runs(experiments(plan))
    # 7 systems x 3 networks on medium, + slow and fast, + easy and hard (edgeis), x 2 seeds
    assert len(runs) == (7 * 3 + 2 + 2) * 2
    keys = [run_key(cell, system, seed) for cell, system, seed in runs]
    assert len(set(keys)) == len(keys)
    main_run = ("edgeis", "synthetic:medium", "wifi-5ghz", "medium", 0)
    users = [e.stem for e in experiments(plan) for c in e.cells
             for s in c.systems if run_key(c, s, 0) == main_run]  # fmt: skip
    assert users == [
        "fig09_iou_cdf", "fig10_networks", "fig11_latency_accuracy", "fig12_camera_speed",
        "fig13_scenes", "fig15_resources", "fig16_ablation",
    ]  # fmt: skip


def _fake_run(calls: Counter):
    """A run function that scores a fixed IoU per system (no simulation)."""
    ious = {"edgeis": 0.9, "eaar": 0.8, "edgeduet": 0.75, "best-effort": 0.6, "edgeis-no-mamt": 0.7,
            "edgeis-no-ciia": 0.78, "edgeis-no-cfrs": 0.86}  # fmt: skip

    def run(cell, system, seed, workdir):
        calls[run_key(cell, system, seed)] += 1
        recorder = ClientRecorder(client_id="d", tracker=system.tracker, resources=VirtualSampler())
        for index in range(int(cell.seconds * 30)):
            recorder.busy(index / 30, 0.012)
            score = FrameScore(ious={1: ious[system.name]}, false_positives=0)
            recorder.frame(12.0, 100.0, capture_s=index / 30, has_result=True)
            recorder.scored(score, has_result=True)
        return recorder.report(cell.seconds)

    return run


def test_run_paper_writes_every_figure_and_json_from_shared_runs(tmp_path):
    calls: Counter = Counter()
    plan = _plan(tmp_path, systems=("edgeis", "eaar", "best-effort"))
    out = tmp_path / "paper"
    stream = io.StringIO()
    problems = run_paper(plan, out, stream=stream, run=_fake_run(calls))
    assert problems == []
    assert set(calls.values()) == {1}  # no run twice
    # (edgeis, eaar, best-effort + 3 ablations) x 3 networks + 2 speeds + 2 scenes
    assert len(calls) == 6 * 3 + 4
    for stem in FIGURES:
        assert cv2.imread(str(out / f"{stem}.png")) is not None, stem
        assert json.loads((out / f"{stem}.json").read_text())
    fig10 = json.loads((out / "fig10_networks.json").read_text())
    assert [d["config"]["network"] for d in fig10["documents"]] == [
        "wifi-2.4ghz", "wifi-5ghz", "lte"
    ]  # fmt: skip
    _, ablation = read_plot_data(out / "fig16_ablation.png")
    assert ablation["mean_iou"]["edgeis-no-mamt"] == [pytest.approx(0.7)] * 3
    _, cdf = read_plot_data(out / "fig09_iou_cdf.png")
    assert cdf["best-effort"] == {"false_rate_075": 1.0, "objects": 60}
    assert stream.getvalue().count("\n") == len(calls)  # one line per run, not a TTY


def test_run_paper_reports_a_figure_it_could_not_make(tmp_path):
    plan = _plan(tmp_path, systems=("edgeis",), networks=("lte",), presets=("easy",),
                 motions=("fast",))  # fmt: skip
    (tmp_path / "bench.json").write_text(json.dumps({"variants": []}))
    stream = io.StringIO()
    problems = run_paper(plan, tmp_path / "out", stream=stream, run=_fake_run(Counter()))
    assert len(problems) == 1 and problems[0].startswith("fig14_inference_breakdown")
    assert stream.getvalue().startswith("edgeis eval --paper: fig14")  # said before the runs
    assert (tmp_path / "out" / "fig16_ablation.png").exists()


def test_progress_draws_a_bar_on_a_terminal_and_lines_elsewhere():
    ticks = iter([0.0, 0.0, 1.0, 1.0, 3.0, 3.0, 3.0])
    stream = io.StringIO()
    progress = Progress(2, stream=stream, interactive=True, width=10, clock=lambda: next(ticks))
    progress.start("edgeis lte")
    progress.done()
    assert progress.line().startswith("[#####.....] 1/2  edgeis lte")
    assert "\r" in stream.getvalue()
    logged = io.StringIO()
    plain = Progress(1, stream=logged, interactive=False)
    plain.start("eaar wifi-5ghz")
    plain.done("IoU 0.800")
    assert (
        logged.getvalue().startswith("[1/1] eaar wifi-5ghz (") and "IoU 0.800" in logged.getvalue()
    )
    assert format_duration(65) == "1m05s" and format_duration(3720) == "1h02m"


def test_paper_rejects_flags_it_sets_itself(tmp_path, capsys):
    code = main(["eval", "--paper", str(tmp_path), "--json", str(tmp_path / "x.json")])
    assert code == 2 and "drop ['--json']" in capsys.readouterr().err


@pytest.mark.slow
def test_a_tiny_paper_run_in_sim_writes_every_figure(tmp_path):
    """A real sim run of the reduced set (two systems, one network; ~20 s on a busy 2-core box)."""
    bench = tmp_path / "bench.json"
    bench.write_text(json.dumps(BENCH))
    out = tmp_path / "paper"
    code = main([
        "eval", "--paper", str(out), "--systems", "edgeis,best-effort", "--networks",
        "wifi-5ghz", "--seconds", "0.2", "--device-ms", "10,5,3", "--edge-profile", "ms:40",
        "--edge-bench", str(bench),
    ])  # fmt: skip
    assert code == 0
    for stem in FIGURES:
        image = cv2.imread(str(out / f"{stem}.png"))
        assert image is not None and image.shape[2] == 3, stem
    fig09 = json.loads((out / "fig09_iou_cdf.json").read_text())
    (document,) = fig09["documents"]
    for row in document["systems"]:
        assert sum(row["iou_histogram"]) == row["objects_scored"]
        assert row["resources"][0]["t_s"] == [0.2]
    assert document["config"]["seconds"] == 0.2
