"""The figures of a field run: per device, per server, per system, fairness and the ramp's knee.

Jain's fairness index of values x_1..x_n is (sum x)^2 / (n sum x^2): 1 when all are equal,
1/n when one device has everything. ``order_gain_bound``: what any serving order could add to
the mean IoU (``edgeis.evaluation.field.headroom``). The knee of a ramp is the smallest device
count at which a system's mean IoU falls below ``KNEE_SHARE`` of its one-device value (None if it
never does).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from edgeis.evaluation.field.engine import FieldEdge, FieldWorld
from edgeis.evaluation.field.headroom import order_gain_bound

KNEE_SHARE = 0.9


def jain_index(values: Sequence[float]) -> float:
    """Jain's fairness index of ``values`` (NaN for none, 1 when all are 0)."""
    finite = [v for v in values if not math.isnan(v)]
    if not finite:
        return float("nan")
    total_sq = sum(v * v for v in finite)
    if total_sq == 0:
        return 1.0
    return sum(finite) ** 2 / (len(finite) * total_sq)


def _clean(value: object) -> object:
    """NaN as None, numpy scalars as Python numbers (JSON has no NaN)."""
    if isinstance(value, float | np.floating):
        return None if math.isnan(float(value)) else round(float(value), 6)
    return value


def device_rows(world: FieldWorld) -> list[dict[str, object]]:
    """One row per device: its network and its report's figures, and results per second."""
    rows = []
    for device in world.devices:
        report = device.report()
        rows.append({
            "name": device.spec.name, "network": device.spec.network,
            "link": device.spec.profile.name,
            "source": device.spec.source, "server": report.server_id,
            "fps": report.fps,
            "device_ms_p50": report.device_ms_p50, "device_ms_p95": report.device_ms_p95,
            "offloads": report.offloads_sent,
            "results_per_s": report.offloads_answered / report.seconds if report.seconds else 0.0,
            "rtt_ms_p50": report.rtt_ms_p50, "rtt_ms_p95": report.rtt_ms_p95,
            "mask_age_ms_p50": report.mask_age_ms_p50, "mask_age_ms_p95": report.mask_age_ms_p95,
            "mean_iou": report.mean_iou, "false_rate_05": report.false_rate_05,
            "false_rate_075": report.false_rate_075,
            "bytes_up": report.bytes_up, "bytes_down": report.bytes_down,
            "errors": dict(report.errors),
            "queue_wait_ms_mean": device.recorder.server_queued_ms.mean(),
            "iou_per_age_s": device.sensitivity.iou_per_age_s(),
        })  # fmt: skip
    return [{k: _clean(v) for k, v in row.items()} for row in rows]


def server_row(edge: FieldEdge, seconds: float) -> dict[str, object]:
    """One server: model utilisation (busy share of the run; a model call still running when
    the run ends counts whole), queue depth p95 as arriving requests saw it, batch-size
    histogram, replies by status."""
    depths = edge.counters.queue_depths
    return {
        "server_id": edge.server_id,
        "utilisation": _clean(edge.counters.busy_ms / (seconds * 1e3) if seconds else math.nan),
        "queue_depth_p95": _clean(float(np.percentile(depths, 95)) if depths else math.nan),
        "batch_sizes": {str(k): v for k, v in sorted(edge.counters.batch_sizes.items())},
        "statuses": dict(sorted(edge.counters.statuses.items())),
        "refusals": sum(n for status, n in edge.counters.statuses.items() if status != "OK"),
    }


def system_summary(name: str, devices: list[dict[str, object]]) -> dict[str, object]:
    """A system's overall figures from its device rows."""
    ious = [float(d["mean_iou"]) for d in devices if d["mean_iou"] is not None]
    rates = [float(d["results_per_s"]) for d in devices]
    mean_iou = float(np.mean(ious)) if ious else math.nan
    falses = [float(d["false_rate_075"]) for d in devices if d["false_rate_075"] is not None]
    ages = [float(d["mask_age_ms_p50"]) for d in devices if d["mask_age_ms_p50"] is not None]
    return {
        "name": name,
        "devices": devices,
        "mean_iou": _clean(mean_iou),
        "false_rate_075": _clean(float(np.mean(falses)) if falses else math.nan),
        "mask_age_ms_p50": _clean(float(np.median(ages)) if ages else math.nan),
        "results_per_s": _clean(float(np.sum(rates))),
        "fairness_results": _clean(jain_index(rates)),
        "fairness_iou": _clean(jain_index(ious)),
        "min_iou_share": _clean(min(ious) / mean_iou if ious and mean_iou > 0 else math.nan),
        "bytes_up": int(sum(int(d["bytes_up"]) for d in devices)),
        "order_gain_bound": _clean(order_gain_bound(devices)),
    }  # fmt: skip


def knee(ramp: Mapping[int, float], single: float) -> int | None:
    """The smallest device count whose mean IoU is below ``KNEE_SHARE`` x ``single``."""
    for count in sorted(ramp):
        if ramp[count] < KNEE_SHARE * single:
            return count
    return None
