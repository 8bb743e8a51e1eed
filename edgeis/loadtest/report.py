"""What a load-test stage reports: a row per device, the servers' summaries, the verdicts.

Targets: every device keeps >= 29 fps on its loop, and its mask age p95 stays below
3 x (its network round trip + model latency). The round trip is the profile's base RTT plus the
time the device's mean request takes to cross the uplink at the profile's rate; the model
latency is the server's published median model time.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence
from dataclasses import dataclass

from edgeis.client.report import ClientReport
from edgeis.loadtest.watch import ServerSummary
from edgeis.netem import resolve_profile

MIN_FPS = 29.0
AGE_FACTOR = 3.0


@dataclass(frozen=True, kw_only=True)
class DeviceRow:
    """One device of a stage. Times in ms; NaN where nothing was measured.

    age_bound_ms: AGE_FACTOR x (network round trip + model latency) for this device;
    meets_fps / meets_age: the two targets.
    """

    client_id: str
    network: str
    server_id: str
    fps: float
    dropped: int
    offloads_answered: int
    errors: dict[str, int]
    rtt_ms_p50: float
    mask_age_ms_p50: float
    mask_age_ms_p95: float
    mean_iou: float
    age_bound_ms: float
    meets_fps: bool
    meets_age: bool

    def to_dict(self) -> dict[str, object]:
        return {k: _json_number(v) for k, v in self.__dict__.items()}


def _json_number(value: object) -> object:
    return None if isinstance(value, float) and math.isnan(value) else value


def network_round_trip_ms(network: str, request_bytes: float) -> float:
    """Base RTT of ``network`` plus the uplink time of a ``request_bytes`` request, ms."""
    profile = resolve_profile(network)
    rate = profile.uplink.rate_bps
    transfer_s = request_bytes * 8 / rate if rate else 0.0
    return (profile.base_rtt_s + transfer_s) * 1e3


def device_row(report: ClientReport, network: str, model_ms: float) -> DeviceRow:
    """The stage row of one device's report; ``model_ms``: its server's median model time."""
    answered = report.offloads_answered
    request_bytes = report.bytes_up / answered if answered else 0.0
    bound = AGE_FACTOR * (network_round_trip_ms(network, request_bytes) + model_ms)
    return DeviceRow(
        client_id=report.client_id,
        network=network,
        server_id=report.server_id,
        fps=report.fps,
        dropped=report.dropped,
        offloads_answered=answered,
        errors=dict(report.errors),
        rtt_ms_p50=report.rtt_ms_p50,
        mask_age_ms_p50=report.mask_age_ms_p50,
        mask_age_ms_p95=report.mask_age_ms_p95,
        mean_iou=report.mean_iou,
        age_bound_ms=bound,
        meets_fps=report.fps >= MIN_FPS,
        meets_age=answered > 0 and report.mask_age_ms_p95 < bound,
    )


@dataclass(frozen=True, kw_only=True)
class StageResult:
    """One ramp stage: ``clients`` devices for ``seconds`` against the servers.

    requests_by_server: Infer + Hello requests each server answered in the stage (the
    distribution of the load); load_average: the host's 1-minute load average at the end.
    """

    clients: int
    seconds: float
    devices: tuple[DeviceRow, ...]
    servers: tuple[ServerSummary, ...]
    load_average: float

    @property
    def saturated(self) -> bool:
        """Whether the stage missed a target: a device under MIN_FPS or over its age bound."""
        return not all(d.meets_fps and d.meets_age for d in self.devices)

    def to_dict(self) -> dict[str, object]:
        fps = [d.fps for d in self.devices]
        return {
            "clients": self.clients,
            "seconds": self.seconds,
            "saturated": self.saturated,
            "fps_min": min(fps),
            "fps_median": statistics.median(fps),
            "devices_meeting_targets": sum(d.meets_fps and d.meets_age for d in self.devices),
            "load_average": self.load_average,
            "requests_by_server": {s.server_id: s.requests for s in self.servers},
            "servers": [{k: _json_number(v) for k, v in s.to_dict().items()} for s in self.servers],
            "devices": [d.to_dict() for d in self.devices],
        }


DEVICE_COLUMNS = (
    ("client", "client_id", "{}"),
    ("network", "network", "{}"),
    ("server", "server_id", "{}"),
    ("fps", "fps", "{:.1f}"),
    ("offloads", "offloads_answered", "{}"),
    ("errors", "errors", "{}"),
    ("rtt p50", "rtt_ms_p50", "{:.0f}"),
    ("age p50", "mask_age_ms_p50", "{:.0f}"),
    ("age p95", "mask_age_ms_p95", "{:.0f}"),
    ("bound", "age_bound_ms", "{:.0f}"),
    ("IoU", "mean_iou", "{:.3f}"),
)

SERVER_COLUMNS = (
    ("server", "server_id", "{}"),
    ("requests", "requests", "{}"),
    ("errors", "errors", "{}"),
    ("batches", "batches", "{}"),
    ("batch", "mean_batch_size", "{:.2f}"),
    ("queue mean", "queue_depth_mean", "{:.2f}"),
    ("queue max", "queue_depth_max", "{}"),
    ("model ms", "model_ms_p50", "{:.1f}"),
)


def format_table(items: Sequence[object], columns: Sequence[tuple[str, str, str]]) -> str:
    """Aligned rows of ``items``' attributes named in ``columns`` (title, attribute, format)."""
    rows = [[title for title, _, _ in columns]]
    for item in items:
        cells = []
        for _, name, fmt in columns:
            value = getattr(item, name)
            if isinstance(value, dict):
                value = ",".join(f"{k}:{v}" for k, v in value.items()) or "-"
            nan = isinstance(value, float) and math.isnan(value)
            cells.append("-" if nan else fmt.format(value))
        rows.append(cells)
    widths = [max(len(row[i]) for row in rows) for i in range(len(columns))]
    return "\n".join(
        "  ".join(c.rjust(w) for c, w in zip(row, widths, strict=True)) for row in rows
    )
