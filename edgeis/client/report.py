"""What a device measures while it runs, and the summary it reports."""

from __future__ import annotations

import math
import os
import random
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

from edgeis.scoring import FrameScore, RunningMetrics


class Samples:
    """A uniform random sample (reservoir, Algorithm R) of at most ``capacity`` values.

    Percentiles of a long run (an 8-hour shift is ~860,000 frames) stay representative while
    memory stays bounded; up to ``capacity`` values every one is kept. Seeded: deterministic.
    """

    def __init__(self, capacity: int = 65_536, seed: int = 0) -> None:
        self._values: list[float] = []
        self._capacity = capacity
        self._seen = 0
        self._last_slot: int | None = None
        self._rng = random.Random(seed)

    def append(self, value: float) -> None:
        self._seen += 1
        self._last_slot = None
        if len(self._values) < self._capacity:
            self._last_slot = len(self._values)
            self._values.append(value)
            return
        slot = self._rng.randrange(self._seen)
        if slot < self._capacity:
            self._values[slot] = value
            self._last_slot = slot

    def replace_last(self, value: float) -> None:
        """Overwrite the value appended last (a simulation's modelled cost for a measured one)."""
        if self._seen == 0:
            raise IndexError("no value to replace")
        if self._last_slot is not None:
            self._values[self._last_slot] = value

    def __len__(self) -> int:
        """Values seen (not only those kept)."""
        return self._seen

    def percentile(self, q: float) -> float:
        """The q-th percentile (0..100) of the kept values, NaN when there are none."""
        return float(np.percentile(self._values, q)) if self._values else float("nan")

    def mean(self) -> float:
        """The mean of the kept values, NaN when there are none."""
        return float(np.mean(self._values)) if self._values else float("nan")


def process_rss_mb() -> float:
    """This process's resident set size now, MiB (``/proc/self/statm``; where there is no
    /proc, the peak RSS from ``getrusage``)."""
    statm = Path("/proc/self/statm")
    try:
        resident_pages = int(statm.read_text().split()[1])
    except (OSError, IndexError, ValueError):
        import resource  # Unix only, and needed only without /proc

        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
        return peak / 1024.0
    return resident_pages * os.sysconf("SC_PAGE_SIZE") / 2**20


class ResourceSeries:
    """A time series of (t_s, cpu_percent, rss_mb) in bounded memory.

    Up to ``capacity`` samples every one is kept; when full, neighbouring pairs are merged (CPU
    averaged, the later RSS kept) and the interval between kept samples doubles, so an 8-hour
    run still reports its whole course.
    """

    def __init__(self, capacity: int = 3600) -> None:
        if capacity < 2:
            raise ValueError(f"capacity must be >= 2, got {capacity}")
        self._capacity = capacity
        self._samples: list[tuple[float, float, float]] = []
        self._stride = 1  # raw samples per kept sample
        self._pending: list[tuple[float, float, float]] = []

    def append(self, t_s: float, cpu_percent: float, rss_mb: float) -> None:
        """One raw sample: seconds since the run started, CPU %, RSS MiB."""
        self._pending.append((t_s, cpu_percent, rss_mb))
        if len(self._pending) < self._stride:
            return
        self._samples.append(_merge(self._pending))
        self._pending = []
        if len(self._samples) >= self._capacity:
            self._samples = [
                _merge(self._samples[i : i + 2]) for i in range(0, len(self._samples), 2)
            ]
            self._stride *= 2

    def samples(self) -> list[tuple[float, float, float]]:
        """The kept samples, the raw ones not yet merged as one more at the end."""
        return self._samples + ([_merge(self._pending)] if self._pending else [])

    def __len__(self) -> int:
        """Samples kept."""
        return len(self.samples())

    def to_dict(self) -> dict[str, list[float]]:
        """Columns ``t_s`` (s since the run started), ``cpu_percent`` (% of one core; over 100
        when several threads run), ``rss_mb`` (MiB)."""
        samples = self.samples()
        return {
            "t_s": [round(t, 3) for t, _, _ in samples],
            "cpu_percent": [round(c, 2) for _, c, _ in samples],
            "rss_mb": [round(r, 2) for _, _, r in samples],
        }


def _merge(samples: list[tuple[float, float, float]]) -> tuple[float, float, float]:
    """Several consecutive samples as one: the last time and RSS, the mean CPU."""
    return samples[-1][0], sum(c for _, c, _ in samples) / len(samples), samples[-1][2]


class ResourceSampler(Protocol):
    """Samples the device's CPU and memory about once a second of run time."""

    series: ResourceSeries

    def on_frame(self) -> None:
        """Called once per processed frame (the live device thread); must be cheap."""

    def on_busy(self, start_s: float, seconds: float) -> None:
        """The device thread computed from ``start_s`` for ``seconds`` (virtual time, s)."""

    def finish(self, run_s: float) -> None:
        """The run ended after ``run_s`` s: close the last sample where it has one."""


class ProcessSampler:
    """Live mode: this process's own CPU share and RSS, once per wall-clock second.

    CPU % is process CPU time (all threads: device, event loop, zenoh) over wall time since the
    previous sample, x 100. Ticked from ``on_frame``: one clock read per frame, a /proc read
    per second.
    """

    def __init__(
        self,
        *,
        interval_s: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
        cpu_clock: Callable[[], float] = time.process_time,
        rss_mb: Callable[[], float] = process_rss_mb,
    ) -> None:
        self.series = ResourceSeries()
        self._interval_s = interval_s
        self._clock, self._cpu_clock, self._rss_mb = clock, cpu_clock, rss_mb
        self._t0: float | None = None
        self._last_wall = 0.0
        self._last_cpu = 0.0

    def on_frame(self) -> None:
        now = self._clock()
        if self._t0 is None:
            self._t0, self._last_wall, self._last_cpu = now, now, self._cpu_clock()
            return
        if now - self._last_wall < self._interval_s:
            return
        cpu = self._cpu_clock()
        share = (cpu - self._last_cpu) / (now - self._last_wall) * 100.0
        self.series.append(now - self._t0, share, self._rss_mb())
        self._last_wall, self._last_cpu = now, cpu

    def on_busy(self, start_s: float, seconds: float) -> None:
        return None  # the process CPU clock already counts the device thread

    def finish(self, run_s: float) -> None:
        return None


class VirtualSampler:
    """Sim mode: the device thread's busy share of each virtual second, and the process RSS.

    Busy intervals (``on_busy``) are split over the one-second bins they cover; a bin is
    closed (its sample taken, RSS read then) once an interval starts after it. The RSS is the
    whole simulating process's (device, simulated edge and network together).
    """

    def __init__(
        self, *, interval_s: float = 1.0, rss_mb: Callable[[], float] = process_rss_mb
    ) -> None:
        self.series = ResourceSeries()
        self._interval_s = interval_s
        self._rss_mb = rss_mb
        self._bin = 0  # index of the open bin
        self._busy_s = 0.0  # busy time in the open bin

    def on_frame(self) -> None:
        return None

    def on_busy(self, start_s: float, seconds: float) -> None:
        start_s = max(start_s, self._bin * self._interval_s)  # late reports go to the open bin
        end_s = start_s + max(seconds, 0.0)
        while True:
            bin_end_s = (self._bin + 1) * self._interval_s
            if start_s >= bin_end_s:
                self._close(self._interval_s)
                continue
            self._busy_s += min(end_s, bin_end_s) - start_s
            if end_s <= bin_end_s:
                return
            start_s = bin_end_s

    def finish(self, run_s: float) -> None:
        while (self._bin + 1) * self._interval_s <= run_s + 1e-9:
            self._close(self._interval_s)
        partial_s = run_s - self._bin * self._interval_s
        if partial_s > 1e-9:
            self._close(partial_s)

    def _close(self, length_s: float) -> None:
        t_s = self._bin * self._interval_s + length_s
        self.series.append(t_s, min(self._busy_s / length_s, 1.0) * 100.0, self._rss_mb())
        self._bin += 1
        self._busy_s = 0.0


@dataclass(frozen=True)
class ClientReport:
    """One device's run. Times in ms, sizes in bytes; NaN where nothing was measured.

    frames: frames processed; dropped: camera frames skipped because the device was busy;
    fps: frames processed per second of run time; offloads_*: requests sent, answered OK, failed
    (by status name in ``errors``); no_server: frames the policy would have sent while no edge
    server was known; rtt_ms_*: request round trip; device_ms_*: per-frame device
    compute for the mask shown (tracking and composition, not the camera or the metrics);
    mask_age_ms_*: capture-to-display age of the edge result a shown mask derives from;
    mean_iou / false_rate_*: against ground truth (NaN when the source has none);
    iou_histogram: scored objects per IoU bin (``RunningMetrics.iou_histogram``: 100 bins of
    0.01 over [0, 1]), summing to ``objects_scored``; first_mask_s: capture time (s from the
    run's start) of the first frame shown with an edge result's masks (NaN: none came), and
    mean_iou_after_first_mask the mean IoU from that frame on (before it every object scores 0:
    in a short run that start-up weighs on ``mean_iou``); server_model_ms_p50: the model time
    the accepted replies report (``ServerTimings.model_ms``); resources: the device's CPU and memory
    about once a second (``ResourceSeries.to_dict`` columns ``t_s``, ``cpu_percent``,
    ``rss_mb``; empty for runs under a second).
    """

    client_id: str
    server_id: str
    tracker: str
    seconds: float
    frames: int
    dropped: int
    fps: float
    offloads_sent: int
    offloads_answered: int
    offloads_failed: int
    no_server: int
    errors: dict[str, int]
    rtt_ms_p50: float
    rtt_ms_p95: float
    device_ms_p50: float
    device_ms_p95: float
    mask_age_ms_p50: float
    mask_age_ms_p95: float
    mean_iou: float
    false_rate_05: float
    false_rate_075: float
    objects_scored: int
    bytes_up: int
    bytes_down: int
    iou_histogram: tuple[int, ...] = ()
    first_mask_s: float = float("nan")
    mean_iou_after_first_mask: float = float("nan")
    server_model_ms_p50: float = float("nan")
    # host measurements (the RSS differs run to run): not part of a report's equality
    resources: dict[str, list[float]] = field(default_factory=dict, compare=False)

    def to_dict(self) -> dict[str, object]:
        return asdict(self)


@dataclass
class ClientRecorder:
    """Collects per-frame and per-request measurements on the device."""

    client_id: str
    tracker: str
    frames: int = 0
    dropped: int = 0
    offloads_sent: int = 0
    offloads_answered: int = 0
    no_server: int = 0
    errors: Counter[str] = field(default_factory=Counter)
    bytes_up: int = 0
    bytes_down: int = 0
    server_id: str = ""
    rtt_ms: Samples = field(default_factory=Samples)
    server_model_ms: Samples = field(default_factory=Samples)
    server_queued_ms: Samples = field(default_factory=Samples)  # each reply's wait in the queue
    device_ms: Samples = field(default_factory=Samples)
    mask_age_ms: Samples = field(default_factory=Samples)
    accuracy: RunningMetrics = field(default_factory=RunningMetrics)
    accuracy_after_first_mask: RunningMetrics = field(default_factory=RunningMetrics)
    first_mask_s: float = float("nan")
    resources: ResourceSampler = field(default_factory=ProcessSampler)

    def frame(
        self, device_ms: float, mask_age_ms: float | None, *, capture_s: float, has_result: bool
    ) -> None:
        """One processed frame: its device compute, the age of the mask shown, its capture time
        (s from the run's start) and whether an edge result had come by then."""
        self.resources.on_frame()
        self.frames += 1
        self.device_ms.append(device_ms)
        if mask_age_ms is not None:
            self.mask_age_ms.append(mask_age_ms)
        if has_result and math.isnan(self.first_mask_s):
            self.first_mask_s = capture_s

    def scored(self, score: FrameScore, *, has_result: bool) -> None:
        """The accuracy of the frame recorded last, against its ground truth."""
        self.accuracy.add(score)
        if has_result:
            self.accuracy_after_first_mask.add(score)

    def answered(self, rtt_ms: float, bytes_up: int, bytes_down: int) -> None:
        self.offloads_answered += 1
        self.rtt_ms.append(rtt_ms)
        self.bytes_up += bytes_up
        self.bytes_down += bytes_down

    def failed(self, reason: str) -> None:
        self.errors[reason] += 1

    def busy(self, start_s: float, seconds: float) -> None:
        """The device thread was busy from ``start_s`` for ``seconds`` (sim's virtual clock, s):
        feeds a ``VirtualSampler``; ignored by the live one."""
        self.resources.on_busy(start_s, seconds)

    def report(self, seconds: float) -> ClientReport:
        scored = self.accuracy.count > 0
        self.resources.finish(seconds)
        return ClientReport(
            client_id=self.client_id,
            server_id=self.server_id,
            tracker=self.tracker,
            seconds=seconds,
            frames=self.frames,
            dropped=self.dropped,
            fps=self.frames / seconds if seconds > 0 else 0.0,
            offloads_sent=self.offloads_sent,
            offloads_answered=self.offloads_answered,
            offloads_failed=sum(self.errors.values()),
            no_server=self.no_server,
            errors=dict(self.errors),
            rtt_ms_p50=self.rtt_ms.percentile(50),
            rtt_ms_p95=self.rtt_ms.percentile(95),
            device_ms_p50=self.device_ms.percentile(50),
            device_ms_p95=self.device_ms.percentile(95),
            mask_age_ms_p50=self.mask_age_ms.percentile(50),
            mask_age_ms_p95=self.mask_age_ms.percentile(95),
            mean_iou=self.accuracy.mean_iou if scored else float("nan"),
            false_rate_05=self.accuracy.false_rate(0.5) if scored else float("nan"),
            false_rate_075=self.accuracy.false_rate(0.75) if scored else float("nan"),
            objects_scored=self.accuracy.count,
            bytes_up=self.bytes_up,
            bytes_down=self.bytes_down,
            iou_histogram=self.accuracy.iou_histogram,
            first_mask_s=self.first_mask_s,
            server_model_ms_p50=self.server_model_ms.percentile(50),
            mean_iou_after_first_mask=(
                self.accuracy_after_first_mask.mean_iou
                if self.accuracy_after_first_mask.count
                else float("nan")
            ),
            resources=self.resources.series.to_dict(),
        )
