"""The device's periodic status line and its end-of-run table, for a person watching a device.

Every few seconds, at INFO on the ``edgeis.status`` logger (``edgeis-client --quiet`` turns it
off)::

    device-0: 9.4 fps, 12 offloads answered, rtt p50 48 ms, mask age p50 120 ms, server edge-0,
    link lte

(one line). fps is over the last period; the counts and medians are since the run started. With
no server yet, ``server`` says which endpoint the device waits on.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from edgeis.client.config import ClientConfig
from edgeis.client.report import ClientRecorder, ClientReport

STATUS_PERIOD_S = 5.0
status_log = logging.getLogger("edgeis.status")


def endpoint_text(config: ClientConfig) -> str:
    """Where the device looks for edge servers: its connect endpoints, or its zenoh file."""
    zenoh = config.zenoh
    if zenoh.connect:
        return ", ".join(zenoh.connect)
    if zenoh.config_file is not None:
        return f"the endpoints of {zenoh.config_file}"
    return "multicast scouting" if zenoh.multicast_scouting else "no endpoint (set --connect)"


def link_text(config: ClientConfig) -> str:
    """The link to the edge: the emulated profile's name, or "direct"."""
    return "direct" if config.network == "none" else config.network


@dataclass(frozen=True)
class DeviceSample:
    """A device's cumulative counts at ``t_s`` (monotonic s)."""

    t_s: float
    frames: int


def _ms(value: float) -> str:
    return "-" if math.isnan(value) else f"{value:.0f} ms"


def format_status(
    config: ClientConfig, recorder: ClientRecorder, before: DeviceSample, after: DeviceSample
) -> str:
    """The status line between two samples of ``recorder``."""
    span = max(after.t_s - before.t_s, 1e-9)
    fps = (after.frames - before.frames) / span
    server = recorder.server_id or f"none (waiting on {endpoint_text(config)})"
    if after.frames == 0:  # opening the source, preloading, waiting for a server
        return f"{config.client_id}: starting, server {server}, link {link_text(config)}"
    return (
        f"{config.client_id}: {fps:.1f} fps, {recorder.offloads_answered} offloads answered, "
        f"rtt p50 {_ms(recorder.rtt_ms.percentile(50))}, "
        f"mask age p50 {_ms(recorder.mask_age_ms.percentile(50))}, "
        f"server {server}, link {link_text(config)}"
    )


async def log_status(
    config: ClientConfig,
    recorder: ClientRecorder,
    period_s: float = STATUS_PERIOD_S,
    *,
    clock: Callable[[], float] = time.monotonic,
) -> None:
    """Log the status line every ``period_s`` seconds until cancelled."""
    before = DeviceSample(clock(), recorder.frames)
    while True:
        await asyncio.sleep(period_s)
        after = DeviceSample(clock(), recorder.frames)
        status_log.info(format_status(config, recorder, before, after))
        before = after


SUMMARY_ROWS: tuple[tuple[str, str | tuple[str, ...], str], ...] = (
    ("device", "client_id", "{}"),
    ("server", "server_id", "{}"),
    ("tracker", "tracker", "{}"),
    ("run time", "seconds", "{:.1f} s"),
    ("frames", "frames", "{}"),
    ("frames skipped", "dropped", "{}"),
    ("fps", "fps", "{:.1f}"),
    ("offloads sent", "offloads_sent", "{}"),
    ("offloads answered", "offloads_answered", "{}"),
    ("offloads failed", "offloads_failed", "{}"),
    ("frames with no server", "no_server", "{}"),
    ("rtt p50 / p95", ("rtt_ms_p50", "rtt_ms_p95"), "{:.1f} / {:.1f} ms"),
    ("device p50 / p95", ("device_ms_p50", "device_ms_p95"), "{:.1f} / {:.1f} ms"),
    ("mask age p50 / p95", ("mask_age_ms_p50", "mask_age_ms_p95"), "{:.0f} / {:.0f} ms"),
    ("mean IoU", "mean_iou", "{:.3f}"),
    ("mean IoU after first mask", "mean_iou_after_first_mask", "{:.3f}"),
    ("first mask at", "first_mask_s", "{:.2f} s"),
    ("false rate @0.5 / @0.75", ("false_rate_05", "false_rate_075"), "{:.3f} / {:.3f}"),
    ("bytes up / down", ("bytes_up", "bytes_down"), "{:,} / {:,}"),
)


def summary_table(report: ClientReport) -> str:
    """The report as an aligned two-column table ("-" where nothing was measured), and the
    errors by status when there were any."""
    data = report.to_dict()
    rows: list[tuple[str, str]] = []
    for title, keys, fmt in SUMMARY_ROWS:
        values = [data[k] for k in ((keys,) if isinstance(keys, str) else keys)]
        missing = any(isinstance(v, float) and math.isnan(v) for v in values) or values == [""]
        rows.append((title, "-" if missing else fmt.format(*values)))
    if report.errors:
        errors = ", ".join(f"{name} {count}" for name, count in sorted(report.errors.items()))
        rows.append(("errors", errors))
    width = max(len(title) for title, _ in rows)
    return "\n".join(f"{title.ljust(width)}  {value}" for title, value in rows)
