"""The per-object IoU histogram of RunningMetrics and the device's CPU / memory samplers."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from edgeis.client.report import (
    ClientRecorder,
    ProcessSampler,
    ResourceSeries,
    VirtualSampler,
    process_rss_mb,
)
from edgeis.scoring import FrameScore, RunningMetrics


def _score(*ious: float) -> FrameScore:
    return FrameScore(ious={k + 1: v for k, v in enumerate(ious)}, false_positives=0)


def test_histogram_sums_to_objects_scored_and_puts_edges_in_the_upper_bin():
    metrics = RunningMetrics()
    metrics.add(_score(0.0, 0.005, 0.75, 1.0))
    metrics.add(_score(0.7499, 0.5))
    metrics.add(_score())
    histogram = metrics.iou_histogram
    assert len(histogram) == 100 and sum(histogram) == metrics.count == 6
    assert histogram[0] == 2 and histogram[74] == 1 and histogram[75] == 1
    assert histogram[50] == 1 and histogram[99] == 1  # IoU 1.0 goes in the last bin
    # the thresholds are bin edges, so the histogram gives the exact false rates
    assert sum(histogram[:75]) / metrics.count == metrics.false_rate(0.75)
    assert sum(histogram[:50]) / metrics.count == metrics.false_rate(0.5)


def test_histogram_bins_are_configurable_and_must_be_positive():
    metrics = RunningMetrics(histogram_bins=4)
    metrics.add(_score(0.1, 0.3, 0.6, 0.99))
    assert metrics.iou_histogram == (1, 1, 1, 1)
    with pytest.raises(ValueError, match="histogram_bins"):
        RunningMetrics(histogram_bins=0)


class _Clock:
    def __init__(self) -> None:
        self.wall = 0.0
        self.cpu = 0.0

    def advance(self, wall_s: float, cpu_s: float) -> None:
        self.wall += wall_s
        self.cpu += cpu_s


def test_process_sampler_records_cpu_share_and_rss_once_per_second():
    clock = _Clock()
    sampler = ProcessSampler(
        clock=lambda: clock.wall, cpu_clock=lambda: clock.cpu, rss_mb=lambda: 123.0
    )
    sampler.on_frame()  # the first frame starts the clock
    for _ in range(24):  # 1.5 s of frames at 16 fps, each half a frame interval of CPU: 50 %
        clock.advance(0.0625, 0.03125)
        sampler.on_frame()
    for _ in range(16):  # 1 s at 100 %
        clock.advance(0.0625, 0.0625)
        sampler.on_frame()
    sampler.finish(2.5)
    series = sampler.series.to_dict()
    assert series["t_s"] == pytest.approx([1.0, 2.0])
    assert series["cpu_percent"] == pytest.approx([50.0, 75.0])
    assert series["rss_mb"] == [123.0, 123.0]


def test_virtual_sampler_splits_busy_time_over_virtual_seconds():
    sampler = VirtualSampler(rss_mb=lambda: 50.0)
    sampler.on_busy(0.0, 0.25)
    sampler.on_busy(0.9, 0.2)  # 0.1 s in second 0, 0.1 s in second 1
    sampler.on_busy(1.5, 0.1)
    sampler.on_busy(3.2, 0.1)  # second 2 stays idle
    sampler.finish(3.5)
    series = sampler.series.to_dict()
    assert series["t_s"] == [1.0, 2.0, 3.0, 3.5]
    assert series["cpu_percent"] == pytest.approx([35.0, 20.0, 0.0, 20.0])
    assert series["rss_mb"] == [50.0] * 4


def test_resource_series_stays_bounded_by_merging_neighbours():
    series = ResourceSeries(capacity=4)
    for t in range(1, 11):
        series.append(float(t), float(t * 10), float(t))
    data = series.to_dict()
    assert len(series) <= 4
    assert data["t_s"] == [4.0, 8.0, 10.0]  # every 4 samples as one, the last 2 still pending
    assert data["cpu_percent"] == pytest.approx([25.0, 65.0, 95.0])  # their mean CPU
    assert data["rss_mb"] == [4.0, 8.0, 10.0]  # their last RSS


def test_recorder_report_carries_histogram_and_series():
    recorder = ClientRecorder(client_id="d", tracker="t", resources=VirtualSampler())
    for index in range(45):
        recorder.busy(index / 30, 0.01)
        recorder.frame(10.0, None, capture_s=index / 30, has_result=False)
        recorder.scored(_score(0.9, 0.2), has_result=False)
    report = recorder.report(1.5)
    assert sum(report.iou_histogram) == report.objects_scored == 90
    assert report.resources["t_s"] == [1.0, 1.5]
    assert report.resources["cpu_percent"] == pytest.approx([30.0, 30.0])
    assert report.to_dict()["iou_histogram"] == report.iou_histogram


def test_recorder_reports_the_first_mask_and_the_iou_from_it_on():
    recorder = ClientRecorder(client_id="d", tracker="t", resources=VirtualSampler())
    for index in range(30):
        has_result = index >= 10  # the first edge result is shown on frame 10
        iou = 0.8 if has_result else 0.0  # before it every object scores 0
        recorder.frame(10.0, None, capture_s=index / 30, has_result=has_result)
        recorder.scored(_score(iou, iou), has_result=has_result)
    report = recorder.report(1.0)
    assert report.first_mask_s == pytest.approx(10 / 30)
    assert report.mean_iou_after_first_mask == pytest.approx(0.8)
    assert report.mean_iou == pytest.approx(0.8 * 20 / 30)
    quiet = ClientRecorder(client_id="d", tracker="t", resources=VirtualSampler())
    quiet.frame(10.0, None, capture_s=0.0, has_result=False)
    quiet.scored(_score(0.0, 0.0), has_result=False)
    assert math.isnan(quiet.report(1.0).first_mask_s)
    assert math.isnan(quiet.report(1.0).mean_iou_after_first_mask)


def test_process_rss_is_this_process_size_in_mib():
    """Against the kernel's own VmRSS (KiB): a unit slip (KiB, pages) is off by 1000x or 4x.
    (An allocation's growth is no check: the allocator may reuse pages already resident.)"""
    status = Path("/proc/self/status")
    if not status.is_file():
        pytest.skip("needs /proc to read the kernel's own figure")
    vm_rss_kib = next(int(line.split()[1]) for line in status.read_text().splitlines()
                      if line.startswith("VmRSS:"))  # fmt: skip
    assert process_rss_mb() == pytest.approx(vm_rss_kib / 1024, rel=0.05)
