"""The transfer-eval harness: transferred masks beat ``hold``; the CLI writes the JSON shape."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from edgeis.cli import main
from edgeis.client.trackers import build_tracker
from edgeis.datasets import SyntheticSource, open_source
from edgeis.evaluation.transfer_eval import evaluate_transfer, expand_datasets


@pytest.mark.parametrize("name", ["edgeis", "flow"])
def test_transfer_beats_hold_at_interval_10(name: str) -> None:
    source = SyntheticSource("easy", seed=0, motion="medium", frames=30)
    hold = evaluate_transfer(
        source, build_tracker("hold", intrinsics=source.intrinsics), interval=10
    )
    mine = evaluate_transfer(source, build_tracker(name, intrinsics=source.intrinsics), interval=10)
    assert mine.frames == hold.frames == 27
    assert len(mine.iou_by_distance) == 9
    assert mine.mean_iou > hold.mean_iou + 0.15
    assert mine.mean_iou > 0.8


def test_late_edge_results_are_carried(shared_data: Path) -> None:
    source = open_source(f"davis:{shared_data / 'davis2016'}:car-shadow")
    hold = evaluate_transfer(
        source, build_tracker("hold", intrinsics=source.intrinsics), interval=10, delay=3, frames=25
    )
    vo = evaluate_transfer(
        source,
        build_tracker("edgeis", intrinsics=source.intrinsics),
        interval=10,
        delay=3,
        frames=25,
    )
    assert vo.mean_iou > hold.mean_iou


def test_cli_writes_the_json_shape(tmp_path: Path) -> None:
    out = tmp_path / "r.json"
    code = main(
        ["transfer-eval", "--dataset", "synthetic:easy:frames=12", "--trackers", "hold,eaar,bound",
         "--interval", "5", "--json", str(out)]
    )  # fmt: skip
    assert code == 0
    rows = json.loads(out.read_text())["results"]
    assert [r["tracker"] for r in rows] == ["hold", "eaar", "bound"]
    for row in rows:
        assert {"sequence", "tracker", "interval", "mean_iou", "false_rate_075", "frames"} <= set(
            row
        )
        assert row["interval"] == 5 and row["frames"] == 9


def test_dataset_expansion() -> None:
    assert expand_datasets("synthetic:hard") == ["synthetic:hard"]
    assert expand_datasets("davis:/d:a,b") == ["davis:/d:a", "davis:/d:b"]
    with pytest.raises(ValueError, match="no DAVIS sequences"):
        expand_datasets("davis:/nonexistent")


def test_similarity_alignment_recovers_a_known_transform() -> None:
    import numpy as np

    from edgeis.client.vo.pose import to_matrix
    from edgeis.evaluation.pose_eval import align_similarity

    rng = np.random.default_rng(0)
    src = rng.normal(0, 1, (40, 3))
    T = to_matrix(np.array([0.2, -0.4, 0.1]), np.array([1.0, -2.0, 0.5]))
    dst = 2.5 * src @ T[:3, :3].T + T[:3, 3]
    s, R, t = align_similarity(src, dst)
    assert abs(s - 2.5) < 1e-9 and np.allclose(R, T[:3, :3]) and np.allclose(t, T[:3, 3])


def test_kitti_pose_accuracy(shared_data: Path, tmp_path: Path, capsys) -> None:
    """The VO on the KITTI clip: at least 95 % of the frames posed, ATE after similarity
    alignment under 2 % of the distance; the printed row leads with the posed share."""
    out = tmp_path / "k.json"
    code = main(
        ["transfer-eval", "--dataset", f"kitti:{shared_data / 'kitti_odometry' / 'seq_a'}",
         "--json", str(out)]
    )  # fmt: skip
    assert code == 0
    (row,) = json.loads(out.read_text())["results"]
    assert row["posed_share"] == row["posed"] / row["frames"] >= 0.95
    assert row["frames"] == 51 and row["path_m"] > 50
    assert row["ate_percent"] < 2.0
    assert row["rpe_rot_deg"] < 0.3
    printed = capsys.readouterr().out
    assert f"posed {row['posed_share']:6.1%} ({row['posed']}/51 frames), ATE" in printed


def test_reference_row_is_the_plain_chained_dis_warp(tmp_path: Path, capsys) -> None:
    """``--reference`` adds a row after the trackers asked for; ``flow`` (DIS medium, chained
    soft warp) scores the same as it; every row carries its per-frame times."""
    out = tmp_path / "r.json"
    code = main(
        ["transfer-eval", "--dataset", "synthetic:easy:frames=12", "--trackers", "flow",
         "--reference", "--interval", "5", "--json", str(out)]
    )  # fmt: skip
    assert code == 0
    rows = json.loads(out.read_text())["results"]
    assert [r["tracker"] for r in rows] == ["flow", "reference"]
    assert rows[0]["per_frame_iou"] == rows[1]["per_frame_iou"]
    for row in rows:
        assert len(row["per_frame_ms"]) == 12 and min(row["per_frame_ms"]) > 0
    summary = [line for line in capsys.readouterr().out.splitlines() if "mean over" in line]
    assert [line.split()[-4] for line in summary] == ["flow", "reference"]
    assert all(float(line.split()[-1]) > 0 for line in summary)  # the p95 ms column
