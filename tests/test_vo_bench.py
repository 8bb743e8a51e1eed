"""The VO tracker benchmark: the DIS-medium yardstick is timed in the same run, and the ratio."""

from __future__ import annotations

import math

from edgeis.bench.vo import run_benchmark, summarise


def test_benchmark_times_the_dis_yardstick_beside_the_tracker() -> None:
    result = run_benchmark("synthetic:easy:frames=6", frames=6, interval=3)
    assert len(result["predict"]) == 6 and len(result["dis_medium"]) == 5
    assert len(result["update"]) == 2
    summary = summarise(result)
    assert summary["dis_medium_median_ms"] > 0
    assert math.isclose(
        summary["median_ratio"], summary["predict_median_ms"] / summary["dis_medium_median_ms"]
    )
    assert summary["p95_ratio"] >= summary["median_ratio"]
    assert len(result["dis_medium_cpu"]) == 5 and summary["cpu_dis_medium_median_ms"] > 0
    assert math.isclose(
        summary["cpu_median_ratio"],
        summary["cpu_predict_median_ms"] / summary["cpu_dis_medium_median_ms"],
    )


def test_several_sources_pool_their_frames() -> None:
    from edgeis.bench.vo import pooled

    a = run_benchmark("synthetic:easy:frames=4", frames=4, interval=2)
    b = run_benchmark("synthetic:easy:seed=1:frames=3", frames=3, interval=2)
    both = pooled([a, b])
    assert both["predict"] == a["predict"] + b["predict"]
    assert len(both["dis_medium"]) == 3 + 2 and len(both["update"]) == 2 + 2
    assert both["stages"]["masks"] == a["stages"]["masks"] + b["stages"]["masks"]
    assert summarise(both)["predict_median_ms"] > 0
