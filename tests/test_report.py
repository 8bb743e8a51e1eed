"""edgeis report: docs/results.md from the results JSON, each table with its provenance."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from edgeis.report import ReportError, render

ROOT = Path(__file__).resolve().parents[1]
PROVENANCE = {"command": "edgeis demo --json demo.json", "cpu": "Test CPU @ 1GHz", "cores": 2,
              "date": "2026-12-21", "load_1m": 0.5}  # fmt: skip


def _write(tmp_path: Path, name: str, doc: dict) -> Path:
    path = tmp_path / name
    path.write_text(json.dumps(doc))
    return path


def _client(name: str, iou: float) -> dict:
    return {"client_id": name, "frames": 240, "fps": 24.0, "offloads_answered": 30,
            "rtt_ms_p50": 206.5, "mask_age_ms_p50": 300.0, "mean_iou": iou,
            "mean_iou_after_first_mask": None, "false_rate_075": 0.4}  # fmt: skip


def test_each_table_names_command_cpu_cores_and_date(tmp_path):
    demo = _write(tmp_path, "demo.json", {"clients": [_client("device-0", 0.6)],
                                          "provenance": PROVENANCE})  # fmt: skip
    transfer = _write(tmp_path, "transfer.json", {"provenance": {**PROVENANCE, "command": "t"},
        "results": [
            {"sequence": "s1", "tracker": "edgeis", "interval": 10, "mean_iou": 0.9,
             "false_rate_075": 0.1, "per_frame_ms": [5.0, 7.0, 9.0]},
            {"sequence": "s2", "tracker": "edgeis", "interval": 10, "mean_iou": 0.8,
             "false_rate_075": 0.2, "per_frame_ms": [6.0]},
            {"sequence": "s1", "tracker": "hold", "interval": 10, "mean_iou": 0.5,
             "false_rate_075": 0.5, "per_frame_ms": [0.1]},
        ]})  # fmt: skip
    text = render([transfer, demo])
    assert text.index("## Demo") < text.index("## Mask transfer")  # by kind, not by name
    assert ("Produced by `edgeis demo --json demo.json` on Test CPU @ 1GHz (2 cores, load "
            "average 0.5 at its start), 2026-12-21.") in text  # fmt: skip
    assert "| device-0 | 240 | 24.0 | 30 | 206.5 | 300 | 0.600 | - | 0.400 |" in text
    assert "| `s1` | 0.900 | 0.500 |" in text and "| `s2` | 0.800 | - |" in text
    assert "| edgeis | 0.850 | 0.150 | 6.5 |" in text  # means over sequences, pooled median
    assert "[`demo.json`](results/demo.json)" in text
    identified = {**PROVENANCE, "cpu_id": "AuthenticAMD family 26 model 2 stepping 1; avx2"}
    demo = _write(tmp_path, "demo.json", {"clients": [_client("device-0", 0.6)],
                                          "provenance": identified})  # fmt: skip
    assert ("on Test CPU @ 1GHz (AuthenticAMD family 26 model 2 stepping 1; avx2, 2 cores, "
            "load average 0.5 at its start)") in render([demo])  # fmt: skip


def test_files_without_provenance_or_of_unknown_kind_are_refused(tmp_path):
    bare = _write(tmp_path, "bare.json", {"clients": [_client("d", 0.5)]})
    with pytest.raises(ReportError, match=r"bare\.json: no provenance"):
        render([bare])
    odd = _write(tmp_path, "odd.json", {"something": 1, "provenance": PROVENANCE})
    with pytest.raises(ReportError, match=r"odd\.json: not a results file edgeis report knows"):
        render([odd])
    broken = _write(tmp_path, "broken.json", {"clients": [{"client_id": "d"}],
                                              "provenance": PROVENANCE})  # fmt: skip
    with pytest.raises(ReportError, match=r"broken\.json: not a demo result"):
        render([broken])


def test_committed_results_page_is_what_its_json_gives():
    results = sorted((ROOT / "docs" / "results").glob("*.json"))
    assert results, "docs/results/ holds the results JSON"
    assert (ROOT / "docs" / "results.md").read_text() == render(results), (
        "docs/results.md is stale: run edgeis report"
    )


def test_readme_results_table_is_what_the_json_gives():
    from edgeis.report import load, readme_block, with_readme_block

    results = sorted((ROOT / "docs" / "results").glob("*.json"))
    readme = (ROOT / "README.md").read_text()
    block = readme_block([(kind, name, doc) for kind, name, _, doc in load(results)])
    assert with_readme_block(readme, block) == readme, "README's table is stale: edgeis report"
    assert "docs/results.md#demo" in block and "docs/results.md#mask-transfer" in block


def test_the_readme_shows_the_chosen_results_in_their_order_and_counts_the_others():
    from edgeis.report import README_RESULTS, load, readme_block

    results = sorted((ROOT / "docs" / "results").glob("*.json"))
    names = {path.name for path in results}
    assert set(README_RESULTS) <= names, "a README_RESULTS file is not in docs/results/"
    documents = [(kind, name, doc) for kind, name, _, doc in load(results)]
    rows = readme_block(documents).splitlines()[3:-1]
    assert len(rows) == len(README_RESULTS) + 1
    assert rows[0].startswith("| Bundled model") and rows[1].startswith("| Demo")
    assert f"[{len(names) - len(README_RESULTS)} more results files](docs/results.md)" in rows[-1]
    alone = [d for d in documents if d[1] == "demo.json"]
    assert "more results files" not in readme_block(alone)


def test_a_readme_without_markers_is_refused():
    from edgeis.report import with_readme_block

    with pytest.raises(ReportError, match="no results markers"):
        with_readme_block("# a readme\n", "table")


def test_accel_eval_table_gives_each_run_and_the_totals(tmp_path):
    def run(sequence: str, ratio: float, appeared: int) -> dict:
        return {"name": "every=4 min_coverage=0.0", "sequence": sequence, "requests": 60,
                "model_time_ratio": ratio, "agreement": 0.99, "agreement_regions_only": 0.985,
                "appeared": appeared, "found_within_two": 1 / 3 if appeared else float("nan"),
                "reference_found_within_two": 2 / 3 if appeared else float("nan"),
                "full_search": {"asked": 1, "coverage": 0, "periodic": 14}}  # fmt: skip

    doc = {"runs": [run("synthetic:medium:seed=7", 0.95, 3)], "totals": [run("all", 0.95, 0)],
           "interval": 5, "threads": 1, "provenance": PROVENANCE}  # fmt: skip
    text = render([_write(tmp_path, "accel-eval.json", doc)])
    assert "## Acceleration on full sequences" in text
    assert "1 torch thread(s). Model time" in text  # a file that does not say its precision
    served = render([_write(tmp_path, "accel-eval.json", {**doc, "backbone_bf16": True})])
    assert "1 torch thread(s), the backbone in bfloat16. Model time" in served
    assert ("| `synthetic:medium:seed=7` | every=4 min_coverage=0.0 | 60 | 0.950 | 0.9900 | "
            "0.9850 | 1 of 3 | 2 of 3 | asked 1, periodic 14 |") in text  # fmt: skip
    total = ("| all | every=4 min_coverage=0.0 | 60 | 0.950 | 0.9900 | 0.9850 | none appeared | "
             "none appeared |")  # fmt: skip
    assert total in text


def test_the_readme_row_of_a_transfer_table_names_its_datasets_and_cores_read_in_the_singular():
    from edgeis.report import headline_rows, provenance_line

    doc = {"provenance": {**PROVENANCE, "cores": 1}, "results": [
        {"sequence": "davis:data:dog", "tracker": "edgeis", "mean_iou": 0.9,
         "false_rate_075": 0.1},
        {"sequence": "davis:data:goat", "tracker": "edgeis", "mean_iou": 0.8,
         "false_rate_075": 0.2},
    ]}  # fmt: skip
    ((title, text),) = [row[:2] for row in headline_rows([(2, doc)])]
    assert title == "Mask transfer" and "mean IoU on davis edgeis 0.850" in text
    assert "(1 core, load average 0.5" in provenance_line(doc, "transfer.json")


def test_the_readme_row_of_a_transfer_table_names_each_synthetic_preset():
    from edgeis.report import headline_rows

    doc = {"provenance": PROVENANCE, "results": [
        {"sequence": f"synthetic:{preset}:seed={seed}:frames=900", "tracker": "edgeis",
         "mean_iou": 0.9, "false_rate_075": 0.1}
        for preset in ("medium", "hard") for seed in (0, 1)
    ]}  # fmt: skip
    ((_, text),) = [row[:2] for row in headline_rows([(2, doc)])]
    assert "mean IoU on synthetic:hard, synthetic:medium edgeis 0.900" in text


def test_the_readme_row_of_a_system_evaluation_names_its_run_and_links_its_own_section():
    from edgeis.report import SECTIONS, headline_rows

    kind = next(k for k, section in enumerate(SECTIONS) if section[0] == "System evaluation")
    doc = {"provenance": PROVENANCE, "systems": [{"name": "edgeis", "mean_iou": 0.8}],
           "config": {"mode": "sim", "network": "lte", "ciia_factor": 0.9517}}  # fmt: skip
    ((_, text),) = [row[:2] for row in headline_rows([(kind, doc)])]
    assert text.startswith("[mean IoU (sim, lte, CIIA x 0.95) edgeis 0.800]")
    del doc["config"]
    ((_, text),) = [row[:2] for row in headline_rows([(kind, doc)])]
    assert text.startswith("[mean IoU (eval) edgeis 0.800]")
    links = [row[1].rsplit("(", 1)[1] for row in headline_rows([(kind, doc)] * 3)]
    assert links == [f"docs/results.md#system-evaluation{n})" for n in ("", "-1", "-2")]


def test_the_device_cost_table_gives_each_source_and_all_frames(tmp_path):
    from edgeis.report import headline_rows

    def summary(median_ms: float, ratio: float) -> dict:
        return {"predict_median_ms": median_ms, "predict_p95_ms": 2 * median_ms,
                "dis_medium_median_ms": median_ms / ratio, "median_ratio": ratio,
                "p95_ratio": 2 * ratio, "cpu_median_ratio": ratio,
                "cpu_p95_ratio": 2 * ratio}  # fmt: skip

    doc = {"source": "davis:data", "core": 1, "dis_medium": [50.0], "summary": summary(20, 0.4),
           "budget": {"median_ratio": 0.5, "p95_ratio": 1.0}, "provenance": PROVENANCE,
           "sources": [{"source": "davis:data:dog", "summary": summary(25, 0.5)},
                       {"source": "davis:data:goat", "summary": summary(15, 0.3)}]}  # fmt: skip
    text = render([_write(tmp_path, "vo-davis.json", doc)])
    assert "## Device per-frame cost" in text and "(budget: median 0.5 x, p95 1 x)" in text
    assert "| `davis:data:dog` | 25.0 | 50.0 | 50.0 | 0.50 | 1.00 | 0.50 | 1.00 |" in text
    assert "| all frames | 20.0 | 40.0 | 50.0 | 0.40 | 0.80 | 0.40 | 0.80 |" in text
    ((title, row),) = [r[:2] for r in headline_rows([(7, doc)])]
    assert title == "Device per-frame cost"
    assert "median 20.0 ms, 0.40 x one DIS-medium call (p95 0.80 x)" in row


def test_a_run_note_rounds_its_float_settings():
    from edgeis.report import _run_note

    note = _run_note({"ciia_factor": 0.9517942166316771, "seconds": 10.0, "seeds": 2})
    assert note == "Run: ciia_factor 0.9518, seconds 10, seeds 2.\n\n"


def test_the_readme_row_of_a_field_run_says_when_every_system_sent_at_the_models_size():
    from edgeis.report import SECTIONS, headline_rows

    kind = next(k for k, section in enumerate(SECTIONS) if section[0] == "Field deployment")
    config = {"devices": 8, "servers": 1, "server": {"order": "need"}, "pacing": 1.0}
    doc = {"provenance": PROVENANCE, "systems": [{"name": "edgeis", "mean_iou": 0.7}],
           "single_device": {"edgeis": 0.88}, "config": config}  # fmt: skip
    ((_, text),) = [row[:2] for row in headline_rows([(kind, doc)])]
    assert text.startswith("[8 devices on one edge server (order need, pacing 1): mean IoU")
    config["seconds"] = 20.0
    ((_, text),) = [row[:2] for row in headline_rows([(kind, doc)])]
    assert text.startswith("[8 devices on one edge server, 20 s (order need, pacing 1): mean IoU")
    config["send_size"] = "model"
    ((_, text),) = [row[:2] for row in headline_rows([(kind, doc)])]
    assert "(order need, pacing 1, frames at the model's input size): mean IoU edgeis 0.700" in text
    config["send_size"] = "auto"
    ((_, text),) = [row[:2] for row in headline_rows([(kind, doc)])]
    assert "pacing 1, frames at the model's input size while the uplink holds results back)" in text
    config["send_size"] = "model"
    config["segmenter"] = "maskrcnn:bundled"
    ((_, text),) = [row[:2] for row in headline_rows([(kind, doc)])]
    assert "input size, the edge running `maskrcnn:bundled` on the frames): mean IoU" in text
    config["tile_qualities"] = "90/80/30"
    ((_, text),) = [row[:2] for row in headline_rows([(kind, doc)])]
    assert "input size, tiles at qualities 90/80/30, the edge running" in text


def test_every_send_size_has_its_words_in_a_run_note():
    from edgeis.client.config import SEND_SIZES
    from edgeis.report import SENT

    assert sorted(SENT) == sorted(SEND_SIZES)


def test_an_eval_run_on_the_edge_model_says_so_where_the_oracle_is_left_unsaid():
    from edgeis.report import EVAL_COLUMNS, SECTIONS, eval_section, headline_rows

    kind = next(k for k, section in enumerate(SECTIONS) if section[0] == "System evaluation")
    config = {"mode": "sim", "network": "lte", "segmenter": "oracle"}
    row = {"name": "edgeis", "mean_iou": 0.7}
    doc = {"provenance": PROVENANCE, "systems": [row], "config": config}
    ((_, text),) = [r[:2] for r in headline_rows([(kind, doc)])]
    assert text.startswith("[mean IoU (sim, lte) edgeis 0.700")
    config["segmenter"] = "maskrcnn:bundled"
    ((_, text),) = [r[:2] for r in headline_rows([(kind, doc)])]
    assert text.startswith("[mean IoU (sim, lte, the edge running `maskrcnn:bundled`) edgeis")
    row.update({key: 0.5 for _, key, _ in EVAL_COLUMNS if key != "name"})
    assert "segmenter maskrcnn:bundled" in eval_section(doc)


def test_an_eval_row_names_its_send_size_tiles_and_a_recorded_link_by_its_files():
    from edgeis.report import SECTIONS, headline_rows

    kind = next(k for k, section in enumerate(SECTIONS) if section[0] == "System evaluation")
    config = {"mode": "sim", "network": "trace:/data/ATT.up,/data/ATT.down", "send_size": "model",
              "tile_qualities": "70/60/25"}  # fmt: skip
    doc = {"provenance": PROVENANCE, "systems": [{"name": "edgeis", "mean_iou": 0.5}],
           "config": config}  # fmt: skip
    ((_, text),) = [r[:2] for r in headline_rows([(kind, doc)])]
    assert text.startswith("[mean IoU (sim, trace:ATT.up,ATT.down, send size model, tiles 70/60/25")


def test_the_live_demo_comparison_gives_its_medians_ratio_and_every_run(tmp_path):
    from edgeis.bench.demo_ab import summarise

    def run(variant: str, index: int, iou: float, model_ms: float) -> dict:
        return {"variant": variant, "run": index, "mean_iou": iou, "model_ms_p50": model_ms,
                "offloads_answered": 40, "clients": []}  # fmt: skip

    runs = [run("accelerated", 0, 0.57, 100.0), run("stock", 0, 0.55, 200.0),
            run("stock", 1, 0.56, 310.0), run("accelerated", 1, 0.58, 300.0),
            run("accelerated", 2, 0.50, 310.0), run("stock", 2, 0.52, 300.0)]  # fmt: skip
    summary = summarise(runs)
    assert summary["accelerated"] == {"runs": 3, "mean_iou": 0.57, "model_ms_p50": 300.0}
    assert summary["stock"]["model_ms_p50"] == 300.0  # the medians' ratio would read 1.0
    assert summary["pair_ratios"] == pytest.approx([0.5, 300 / 310, 310 / 300])
    assert summary["model_time_ratio"] == pytest.approx(300 / 310)  # the pairs' median
    doc = {"demo_runs": runs, "summary": summary, "provenance": PROVENANCE,
           "config": {"pairs": 3, "clients": 2, "seconds": 30.0}}  # fmt: skip
    text = render([_write(tmp_path, "demo-ab.json", doc)])
    assert "## Live demo, accelerated against stock" in text
    assert "`edgeis demo --clients 2 --seconds 30` runs" in text
    assert "the median of the pairs' ratios: 0.968 (pairs: 0.500, 0.968, 1.033)" in text
    assert "| accelerated | 3 | 0.570 | 300.0 |" in text
    assert "| 1 | stock | 0.560 | 310.0 | 40 |" in text


def test_the_acceleration_sweep_gives_each_shares_gain_and_the_share_a_gain_needs(tmp_path):
    def point(factor: float, gain: float) -> dict:
        return {"factor": factor, "mean_iou": 0.75 + gain, "gain": gain, "bytes_up": 1000,
                "bytes_ratio": 1.02, "rtt_ms_p50": 200.0}  # fmt: skip

    doc = {
        "sweep": [{"network": "lte", "reference": {"mean_iou": 0.75, "bytes_up": 980,
                                                   "rtt_ms_p50": 210.0},
                   "systems": [{"name": "edgeis", "points": [point(1.0, 0.0), point(0.8, 0.03)],
                                "share_for_gain": 0.8667}]}],
        "config": {"dataset": "synthetic:medium", "edge_profile": "agx-xavier",
                   "edge_model_ms": 190.0, "seconds": 10.0, "seeds": 2,
                   "device_timing": {"measured": False, "process_ms": 15.0, "prepare_ms": 9.0,
                                     "accept_ms": 5.0},
                   "gain": 0.02, "reference": "edgeis-old-default", "measured_share": 0.965,
                   "measured_share_source": "bench:edge.json"},
        "provenance": PROVENANCE,
    }  # fmt: skip
    text = render([_write(tmp_path, "ciia-sweep.json", doc)])
    assert "## Acceleration a gain needs" in text
    assert "| network | system | old default IoU | share 1 | share 0.8 | share for +0.02 |" in text
    assert "| lte | edgeis | 0.750 | +0.000 at 1.02 x | +0.030 at 1.02 x | 0.867 |" in text
    assert "The share measured by `bench:edge.json`: 0.965." in text
