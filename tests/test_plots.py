"""The paper's figures from eval JSON: valid PNGs showing the values of the rows given, and
clear errors when a field is missing."""

from __future__ import annotations

import sys

import cv2
import pytest

from edgeis.evaluation import plots
from edgeis.evaluation.plots import PlotError, read_plot_data


def _histogram(*pairs: tuple[int, int]) -> list[int]:
    """A 100-bin histogram with ``count`` objects in bin ``k`` for each (k, count)."""
    histogram = [0] * 100
    for k, count in pairs:
        histogram[k] += count
    return histogram


def _row(name: str, **values: object) -> dict[str, object]:
    row: dict[str, object] = {
        "name": name, "mean_iou": 0.8, "false_rate_05": 0.1, "false_rate_075": 0.2,
        "device_ms_p50": 12.0, "device_ms_p95": 20.0, "iou_histogram": _histogram((90, 4)),
        "resources": [{"t_s": [1.0, 2.0], "cpu_percent": [40.0, 60.0], "rss_mb": [100.0, 110.0]}],
    }  # fmt: skip
    row.update(values)
    return row


def _document(rows: list[dict[str, object]], **config: object) -> dict[str, object]:
    base = {"mode": "sim", "dataset": "synthetic:medium", "network": "wifi-5ghz",
            "motion": "medium", "edge_profile": "agx-xavier"}  # fmt: skip
    return {"systems": rows, "config": {**base, **config}}


def _decodes(path) -> None:
    image = cv2.imread(str(path))
    assert image is not None and image.ndim == 3 and min(image.shape[:2]) > 100


def test_iou_cdf_plots_each_system_with_its_false_rate(tmp_path):
    document = _document([
        _row("edgeis", iou_histogram=_histogram((0, 1), (80, 3))),
        _row("eaar", iou_histogram=_histogram((60, 2), (74, 1), (75, 1))),
    ])  # fmt: skip
    path = plots.plot_iou_cdf(document, tmp_path / "fig09.png")
    _decodes(path)
    title, data = read_plot_data(path)
    assert title.startswith("Fig. 9")
    assert data == {
        "edgeis": {"false_rate_075": 0.25, "objects": 4},
        "eaar": {"false_rate_075": 0.75, "objects": 4},
    }


def test_cdf_from_histogram_is_the_share_below_each_edge():
    edges, shares = plots.cdf_from_histogram([1, 0, 3])
    assert edges == pytest.approx([0, 1 / 3, 2 / 3, 1])
    assert shares == [0.0, 0.25, 0.25, 1.0]
    with pytest.raises(PlotError, match="empty"):
        plots.cdf_from_histogram([0, 0])


def test_a_missing_field_names_the_figure_system_and_field(tmp_path):
    row = _row("eaar")
    del row["iou_histogram"]
    with pytest.raises(PlotError, match=r"Fig\. 9: system 'eaar' has no 'iou_histogram'"):
        plots.plot_iou_cdf(_document([row]), tmp_path / "x.png")
    with pytest.raises(PlotError, match="no systems"):
        plots.plot_latency_accuracy({"systems": [], "config": {}}, tmp_path / "x.png")
    with pytest.raises(PlotError, match="'heads_ms'"):
        plots.plot_inference_breakdown(
            {"variants": [{"name": "vanilla", "rpn_ms": 1.0, "total_ms": 2.0}]}, tmp_path / "x.png"
        )
    assert not (tmp_path / "x.png").exists()


def test_false_rate_by_network_groups_systems_per_network(tmp_path):
    documents = [
        _document([_row("edgeis", false_rate_075=0.06), _row("eaar", false_rate_075=0.3)],
                  network="wifi-2.4ghz"),
        _document([_row("edgeis", false_rate_075=0.04), _row("eaar", false_rate_075=None)],
                  network="lte"),
    ]  # fmt: skip
    path = plots.plot_false_rate_by_network(documents, tmp_path / "fig10.png")
    _decodes(path)
    _, data = read_plot_data(path)
    assert data == {
        "networks": ["wifi-2.4ghz", "lte"],
        "false_rate_075": {"edgeis": [0.06, 0.04], "eaar": [0.3, None]},
    }


def test_latency_accuracy_shows_p50_p95_and_iou(tmp_path):
    document = _document([_row("edgeis", device_ms_p50=25.0, device_ms_p95=31.0, mean_iou=0.9)])
    path = plots.plot_latency_accuracy(document, tmp_path / "fig11.png")
    _decodes(path)
    assert read_plot_data(path)[1] == {
        "edgeis": {"device_ms_p50": 25.0, "device_ms_p95": 31.0, "mean_iou": 0.9}
    }


def test_camera_speed_and_scenes_use_their_condition(tmp_path):
    speeds = [_document([_row("edgeis", mean_iou=v)], motion=m)
              for m, v in (("slow", 0.9), ("medium", 0.85), ("fast", 0.8))]  # fmt: skip
    path = plots.plot_camera_speed(speeds, tmp_path / "fig12.png")
    _decodes(path)
    _, data = read_plot_data(path)
    assert data["groups"] == ["slow", "medium", "fast"]
    assert data["mean_iou"] == {"edgeis": [0.9, 0.85, 0.8]}
    scenes = [_document([_row("edgeis")], dataset=f"synthetic:{p}") for p in ("easy", "hard")]
    _, data = read_plot_data(plots.plot_scene_difficulty(scenes, tmp_path / "fig13.png"))
    assert data["groups"] == ["easy", "hard"]


def test_inference_breakdown_stacks_rpn_heads_and_the_rest(tmp_path):
    bench = {"variants": [
        {"name": "vanilla", "rpn_ms": 14.0, "heads_ms": 67.0, "total_ms": 182.0},
        {"name": "+pruning", "rpn_ms": 14.0, "heads_ms": 21.0, "total_ms": 82.0},
    ], "device": "cpu"}  # fmt: skip
    path = plots.plot_inference_breakdown(bench, tmp_path / "fig14.png")
    _decodes(path)
    _, data = read_plot_data(path)
    assert data["vanilla"]["other_ms"] == 101.0 and data["+pruning"]["other_ms"] == 47.0


def test_resources_plot_needs_samples(tmp_path):
    document = _document([_row("edgeis")])
    path = plots.plot_resources(document, tmp_path / "fig15.png")
    _decodes(path)
    _, data = read_plot_data(path)
    assert data["samples"] == [2] and data["cpu_percent_mean"] == [50.0]
    assert data["rss_mb_max"] == [110.0]
    with pytest.raises(PlotError, match="no resource samples"):
        plots.plot_resources(_document([_row("edgeis", resources=[{}])]), tmp_path / "y.png")
    with pytest.raises(PlotError, match="no system 'edgeis'"):
        plots.plot_resources(_document([_row("eaar")]), tmp_path / "y.png")


def test_ablation_needs_every_ablation_system_and_reports_losses(tmp_path):
    ious = {"edgeis": 0.9, "edgeis-no-mamt": 0.72, "edgeis-no-ciia": 0.81,
            "edgeis-no-cfrs": 0.855, "best-effort": 0.6}  # fmt: skip
    document = _document([_row(name, mean_iou=v) for name, v in ious.items()])
    path = plots.plot_ablation([document], tmp_path / "fig16.png")
    _decodes(path)
    _, data = read_plot_data(path)
    assert data["loss_vs_edgeis"]["edgeis-no-mamt"] == [pytest.approx(0.2)]
    assert data["edgeis_gain_vs_best_effort"] == [pytest.approx(0.5)]
    partial = _document([_row("edgeis"), _row("best-effort")])
    with pytest.raises(PlotError, match="edgeis-no-mamt"):
        plots.plot_ablation([partial], tmp_path / "z.png")


def test_eval_figures_writes_what_one_eval_supports(tmp_path):
    written, skipped = plots.eval_figures(_document([_row("edgeis"), _row("eaar")]), tmp_path)
    assert sorted(p.name for p in written) == [
        "fig09_iou_cdf.png", "fig11_latency_accuracy.png", "fig15_resources.png"
    ]  # fmt: skip
    assert len(skipped) == 1 and skipped[0].startswith("fig16")


def test_missing_matplotlib_names_the_extra(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib -> ImportError
    with pytest.raises(PlotError, match=r"pip install 'edgeis\[plots\]'"):
        plots.plot_latency_accuracy(_document([_row("edgeis")]), tmp_path / "x.png")


def test_transfer_sweep_is_a_matplotlib_figure_of_the_mean_curves(tmp_path):
    from edgeis.evaluation.transfer_eval import TransferResult, draw_sweep

    def result(sequence: str, tracker: str, curve: list[float]) -> TransferResult:
        return TransferResult(sequence=sequence, tracker=tracker, interval=4, mean_iou=0.8,
                              false_rate_075=0.1, frames=10, iou_by_distance=curve)  # fmt: skip

    results = [
        result("a", "edgeis", [0.9, 0.8, 0.7]),
        result("b", "edgeis", [0.7, 0.6]),  # a shorter sequence: its mean uses the one it has
        result("a", "hold", [0.6, 0.4, float("nan")]),
    ]
    path = tmp_path / "sweep.png"
    draw_sweep(results, path)
    image = cv2.imread(str(path))
    assert image is not None and image.shape[1] >= 600
    title, data = read_plot_data(path)
    assert "distance from the keyframe" in title
    assert data["edgeis"] == pytest.approx([0.8, 0.7, 0.7])
    assert data["hold"][:2] == pytest.approx([0.6, 0.4]) and data["hold"][2] is None
    with pytest.raises(PlotError, match="no tracker results"):
        plots.plot_transfer_sweep({}, tmp_path / "empty.png")
