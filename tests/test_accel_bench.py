"""``edgeis bench edge`` helpers: perturbed priors from ground truth, agreement with vanilla."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from edgeis.bench.command import add_bench_arguments, run_bench
from edgeis.bench.edge import PriorNoise, perturbed_priors, true_detections
from edgeis.datasets import GroundTruth
from edgeis.scoring import Prediction, agreement
from edgeis.server.config import ServerConfig
from edgeis.server.hardware import BATCH_MARGIN, batch_candidates


def test_perturbed_priors_follow_the_truth() -> None:
    imap = np.zeros((100, 120), np.int32)
    imap[10:50, 20:60] = 1
    imap[60:90, 70:110] = 2
    imap[0:2, 0:2] = 3  # too small to be a prior
    truth = GroundTruth(instance_map=imap, classes={1: 1, 2: 3, 3: 2})
    priors = perturbed_priors(truth, PriorNoise(unknown=0.0), np.random.default_rng(0))
    borders = [[0, 0, 12, 100], [108, 0, 120, 100], [0, 0, 120, 10], [0, 90, 120, 100]]
    assert priors["labels"].tolist() == [1, 3, 0, 0, 0, 0]  # the objects, then the borders
    exact = np.array([[20, 10, 60, 50], [70, 60, 110, 90]], np.float32)
    assert np.abs(priors["boxes"][:2].numpy() - exact).max() < 12
    assert np.allclose(priors["boxes"][2:].numpy(), borders)  # as the server adds them
    unknown = perturbed_priors(truth, PriorNoise(unknown=1.0), np.random.default_rng(0))
    assert unknown["labels"].tolist() == [0] * 6


def test_agreement_matches_within_class() -> None:
    a = np.zeros((10, 10), bool)
    a[:5] = True
    b = np.zeros((10, 10), bool)
    b[5:] = True
    reference = [Prediction(1, a), Prediction(2, b)]
    assert agreement(reference, [Prediction(2, b), Prediction(1, a)]) == [1.0, 1.0]
    assert agreement(reference, [Prediction(2, a)]) == [0.0, 0.0]
    assert agreement([], [Prediction(1, a)]) == []


def test_true_detections_are_the_ones_matching_an_object_well() -> None:
    imap = np.zeros((40, 40), np.int32)
    imap[0:20, 0:20] = 1
    imap[20:40, 20:40] = 2
    truth = GroundTruth(instance_map=imap, classes={1: 1, 2: 1})
    exact = imap == 1
    half = np.zeros((40, 40), bool)
    half[20:40, 20:30] = True  # IoU 0.5 with object 2
    off = np.zeros((40, 40), bool)
    off[0:10, 30:40] = True  # on nothing
    sliver = np.zeros((40, 40), bool)
    sliver[20:40, 20:24] = True  # IoU 0.2 with object 2, under the bar
    detections = [Prediction(1, off), Prediction(1, exact), Prediction(1, half)]
    assert true_detections(detections, truth) == [1, 2]
    assert true_detections([Prediction(1, sliver)], truth) == []
    assert true_detections(detections, None) == []


def test_bench_edge_writes_the_issue_json_shape(tmp_path) -> None:
    parser = argparse.ArgumentParser()
    add_bench_arguments(parser)
    out = tmp_path / "edge.json"
    args = parser.parse_args(
        ["edge", "--weights", "default", "--source", "synthetic:easy:seed=3", "--frames", "2",
         "--batch-rounds", "1", "--json", str(out)]
    )  # fmt: skip
    assert run_bench(args) == 0
    result = json.loads(out.read_text())
    names = [v["name"] for v in result["variants"]]
    assert names == ["vanilla", "+anchors", "+pruning", "+backbone"]
    vanilla, anchors = result["variants"][:2]
    assert vanilla["iou_vs_vanilla"] == 1.0 and vanilla["rpn_cells_share"] == 1.0
    assert vanilla["iou_vs_vanilla_true"] == 1.0
    assert 0.0 < anchors["rpn_cells_share"] <= 1.0
    for variant in result["variants"]:
        for key in ("rpn_ms", "heads_ms", "total_ms", "rois", "iou_vs_gt"):
            assert isinstance(variant[key], float) and variant[key] >= 0.0, key
    assert [b["batch"] for b in result["batching"]] == [1, 2, 4, 8]
    assert all(b["frames_per_s"] > 0 for b in result["batching"])
    assert result["device"].endswith("1 thread(s)")  # the CPU model, then the threads
    assert result["accelerated_default"] is True
    assert result["batching"][0]["against_single"] == 1.0
    ratio = {b["batch"]: b["against_single"] for b in result["batching"]}
    tried = batch_candidates(ServerConfig().max_batch)  # what the server's start-up times
    chosen = result["chosen_batch"]
    assert chosen in tried  # the smallest within the margin of the best the server would try
    assert ratio[chosen] * (1 + BATCH_MARGIN) >= max(ratio[b] for b in tried)
    assert all(ratio[b] * (1 + BATCH_MARGIN) < max(ratio[b] for b in tried) for b in tried
               if b < chosen)  # fmt: skip


def test_the_pruning_bench_times_each_region_count_and_refuses_bad_counts(capsys) -> None:
    from edgeis.bench.pruning import main

    assert main(["--regions", "2,6", "--calls", "2"]) == 0
    rows = capsys.readouterr().out.splitlines()[1:]
    assert [row.split()[0] for row in rows] == ["2", "6"]
    assert all(float(ms) > 0 for row in rows for ms in row.split()[1:])
    with pytest.raises(SystemExit):
        main(["--regions", "two"])
