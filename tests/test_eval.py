"""``edgeis eval``: the JSON shape of a system's row, aggregated over runs, with the IoU
histogram and the resource series."""

from __future__ import annotations

import dataclasses
import json

import pytest

from edgeis.cli import build_parser, main
from edgeis.evaluation.eval_command import config_from_args, plan_from_args, system_row
from edgeis.evaluation.runs import summed_histogram
from tests.test_loadtest import _report


def test_system_row_weights_accuracy_by_objects_and_sums_bytes():
    row = system_row("edgeis", [_report(30.0, 100.0), _report(30.0, 300.0, answered=4)])
    for key in ("name", "mean_iou", "false_rate_05", "false_rate_075", "device_ms_p50",
                "mask_age_ms_p50", "bytes_up"):  # fmt: skip
        assert key in row
    assert row["mean_iou"] == 0.9 and row["offloads"] == 14 and row["runs"] == 2
    assert row["bytes_up"] == 14 * 50_000 and row["mask_age_ms_p95"] == 200.0


def test_eval_sim_writes_the_issue_json_shape(tmp_path):
    out = tmp_path / "eval.json"
    code = main([
        "eval", "--systems", "best-effort", "--dataset", "synthetic:easy", "--network", "none",
        "--mode", "sim", "--edge-profile", "ms:40", "--seconds", "0.5", "--device-ms", "10,5,3",
        "--json", str(out),
    ])  # fmt: skip
    assert code == 0
    data = json.loads(out.read_text())
    (row,) = data["systems"]
    assert row["name"] == "best-effort" and isinstance(row["bytes_up"], int)
    assert data["config"]["mode"] == "sim" and data["config"]["edge_model_ms"] == 40.0


def test_eval_sim_rows_carry_the_iou_histogram_and_the_resource_series(tmp_path):
    out = tmp_path / "eval.json"
    code = main([
        "eval", "--systems", "edgeis", "--dataset", "synthetic:easy", "--network", "wifi-5ghz",
        "--edge-profile", "ms:40", "--seconds", "1.2", "--device-ms", "10,5,3",
        "--json", str(out),
    ])  # fmt: skip
    assert code == 0
    (row,) = json.loads(out.read_text())["systems"]
    assert len(row["iou_histogram"]) == 100
    assert sum(row["iou_histogram"]) == row["objects_scored"] > 0
    below = sum(row["iou_histogram"][:75]) / row["objects_scored"]
    assert below == pytest.approx(row["false_rate_075"], abs=0.02)
    (series,) = row["resources"]
    assert series["t_s"] == [1.0, 1.2]  # one per virtual second, then the partial last one
    # 30 fps x 10 ms processing is 30 % of the device thread, plus encoding and replies
    assert all(30.0 <= c <= 100.0 for c in series["cpu_percent"])
    assert all(r > 0 for r in series["rss_mb"])


def test_eval_rejects_paper_only_flags_without_paper(capsys):
    code = main(["eval", "--systems", "edgeis", "--networks", "lte", "--seconds", "1"])
    assert code == 2 and "--paper" in capsys.readouterr().err


def test_summed_histogram_adds_runs_bin_by_bin_and_refuses_mixed_bins():
    first = dataclasses.replace(_report(30.0, 100.0), iou_histogram=(1, 0, 2))
    second = dataclasses.replace(_report(30.0, 100.0), iou_histogram=(0, 3, 1))
    assert summed_histogram([first, second, _report(30.0, 1.0)]) == [1, 3, 3]
    with pytest.raises(ValueError, match="different bin counts"):
        summed_histogram([first, dataclasses.replace(second, iou_histogram=(1, 1))])


def test_on_device_systems_need_a_mobile_profile(capsys):
    code = main(["eval", "--systems", "mobile-only", "--seconds", "1"])
    assert code == 2 and "--mobile-profile" in capsys.readouterr().err


def test_paper_plan_adds_mobile_only_when_a_mobile_profile_is_given(tmp_path):
    def plan(*flags: str):
        argv = ["eval", "--paper", str(tmp_path), *flags]
        return plan_from_args(build_parser(argv).parse_args(argv))

    assert "mobile-only" not in plan().systems and plan().mobile is None
    with_mobile = plan("--mobile-profile", "ms:300", "--networks", "lte", "--seconds", "2")
    assert with_mobile.systems[-1] == "mobile-only" and with_mobile.mobile.model_ms == 300.0
    assert with_mobile.networks == ("lte",) and with_mobile.seconds == 2.0


def test_send_size_overrides_every_systems_and_is_refused_with_paper(tmp_path, capsys):
    argv = ["eval", "--systems", "edgeis,eaar", "--seconds", "1"]
    config = config_from_args(build_parser(argv).parse_args(argv))
    assert [s.send_size for s in config.systems] == ["auto", "captured"]  # the prior system's own
    argv = ["eval", "--systems", "edgeis,eaar", "--send-size", "model", "--seconds", "1"]
    config = config_from_args(build_parser(argv).parse_args(argv))
    assert [s.send_size for s in config.systems] == ["model", "model"]
    code = main(["eval", "--paper", str(tmp_path), "--send-size", "model"])
    assert code == 2 and "drop --send-size" in capsys.readouterr().err
