"""The runs behind ``edgeis eval``: one system on one source, simulated or live, and the JSON
row that aggregates a system's runs.

``sim`` runs ``edgeis.evaluation.sim`` (virtual clock, deterministic with fixed device costs;
the edge answers with the ground truth, or with the server's Mask R-CNN on the encoded frames);
``live`` runs the real ``edgeis-server`` (the oracle, whose modelled latency is the edge
profile's figure) and one ``edgeis-client`` process per run, over real zenoh and netem. Both
score the masks shown on every processed frame against the ground truth.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from edgeis.client.report import ClientReport
from edgeis.datasets.synthetic.source import lasting
from edgeis.evaluation.edge_profiles import EdgeProfile
from edgeis.evaluation.sim import DeviceTiming, EdgeModel, SimConfig, simulate
from edgeis.evaluation.systems import SystemSpec
from edgeis.processes import (
    device_command,
    free_port,
    run_device_processes,
    start_server,
    stop_process,
)

LIVE_WARMUP_S = 1.5  # an unreported client run that warms a live server up, s


@dataclass(frozen=True, kw_only=True)
class EvalConfig:
    """One evaluation: systems x seeds on ``dataset`` over ``network``.

    dataset: ``synthetic:<preset>`` (seed n of ``seeds`` runs, camera ``motion``) or a source
    spec with its own sequence (``davis:ROOT:SEQ``: one run). mode: ``sim`` | ``live``.
    seconds: per run, s. mobile: the device's own model time, needed by on-device systems
    (``mobile-only``). model: the edge's Mask R-CNN on the encoded frames (sim mode); None: the
    ground-truth oracle.
    """

    systems: tuple[SystemSpec, ...]
    dataset: str
    network: str
    mode: str
    motion: str
    edge: EdgeProfile
    seconds: float
    seeds: int
    timing: DeviceTiming
    mobile: EdgeProfile | None = None
    model: EdgeModel | None = None

    def __post_init__(self) -> None:
        if self.model is not None and self.mode != "sim":
            raise ValueError(
                "the edge's Mask R-CNN runs in sim mode; live mode serves the oracle at the "
                "edge profile's time (edgeis demo runs the model live)"
            )

    def sources(self) -> list[str]:
        """The source spec of each run."""
        if self.dataset.startswith("synthetic:"):
            preset = self.dataset.split(":", 1)[1]
            return [lasting(f"synthetic:{preset}:seed={n}:motion={self.motion}", self.seconds)
                    for n in range(self.seeds)]  # fmt: skip
        return [self.dataset]

    def to_dict(self) -> dict[str, object]:
        """The ``config`` object of the eval JSON."""
        return {
            "dataset": self.dataset, "network": self.network, "mode": self.mode,
            "motion": self.motion, "edge_profile": self.edge.name,
            "edge_model_ms": self.edge.model_ms, "edge_source": self.edge.source,
            "ciia_factor": self.edge.ciia_factor, "ciia_source": self.edge.ciia_source,
            "seconds": self.seconds, "seeds": self.seeds,
            "device_timing": "measured" if self.timing.measured else vars(self.timing),
            "mobile_profile": None if self.mobile is None else self.mobile.name,
            "mobile_model_ms": None if self.mobile is None else self.mobile.model_ms,
            "segmenter": "oracle" if self.model is None else self.model.describe(),
            "send_size": ",".join(sorted({s.send_size for s in self.systems})),
            "tile_qualities": ",".join(
                sorted({s.tile_qualities_text() or "default" for s in self.systems})
            ),
        }  # fmt: skip


def _mobile_ms(config: EvalConfig, system: SystemSpec) -> float:
    """The on-device model time of ``system``, ms (0 for systems that offload)."""
    if not system.on_device:
        return 0.0
    if config.mobile is None:
        raise ValueError(
            f"system {system.name!r} runs the model on the device: give --mobile-profile"
        )
    return config.mobile.latency_ms(accelerated=False)


def run_live(
    config: EvalConfig, system: SystemSpec, source: str, workdir: Path, seed: int
) -> ClientReport:
    """One ``edgeis-client`` process against a fresh ``edgeis-server`` (oracle, modelled time),
    its link seeded with ``seed``, as sim mode seeds it."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    model_ms = config.edge.latency_ms(accelerated=system.accelerated)
    server = start_server(
        endpoint, segmenter="oracle", server_id="eval-edge",
        extra=["--oracle-per-image-ms", str(model_ms), "--rate-limit", "0"],
    )  # fmt: skip
    try:
        # Unreported warm-up: the oracle opens this source's scene (0.4-2 s) for a first client,
        # which sim mode does not model; the measured client then meets a warm server.
        warm_path = workdir / f"{system.name}-warmup.json"
        warm = device_command(
            1, endpoint, source=source, seconds=LIVE_WARMUP_S, network="none",
            json_path=warm_path,
        )  # fmt: skip
        run_device_processes([warm], [warm_path], run_s=LIVE_WARMUP_S)
        path = workdir / f"{system.name}.json"
        command = device_command(
            0, endpoint, source=source, seconds=config.seconds, network=config.network,
            json_path=path, network_seed=seed,
            extra=["--preload", *system.client_flags(on_device_ms=_mobile_ms(config, system))],
        )  # fmt: skip
        (report,) = run_device_processes([command], [path], run_s=config.seconds)
    finally:
        stop_process(server)
    return report


def run_one(config: EvalConfig, system: SystemSpec, seed: int, workdir: Path) -> ClientReport:
    """Run ``seed`` (an index into ``config.sources()``) of ``system``, in the configured mode."""
    source = config.sources()[seed]
    if config.mode == "sim":
        sim = SimConfig(
            system=system, source=source, network=config.network, edge=config.edge,
            seconds=config.seconds, seed=seed, timing=config.timing, mobile=config.mobile,
            model=config.model,
        )  # fmt: skip
        return simulate(sim)
    if config.mode == "live":
        if system.sim_only:
            raise ValueError(f"system {system.name!r} exists in sim mode only")
        return run_live(config, system, source, workdir, seed)
    raise ValueError(f"unknown mode {config.mode!r}; known: sim, live")


def _median(values: Sequence[float]) -> float:
    finite = [v for v in values if not math.isnan(v)]
    return statistics.median(finite) if finite else math.nan


def summed_histogram(reports: Sequence[ClientReport]) -> list[int]:
    """Bin-wise sum of the runs' IoU histograms ([] when no run has one)."""
    histograms = [list(r.iou_histogram) for r in reports if len(r.iou_histogram)]
    if not histograms:
        return []
    sizes = {len(h) for h in histograms}
    if len(sizes) != 1:
        raise ValueError(f"the runs' IoU histograms have different bin counts: {sorted(sizes)}")
    return [sum(column) for column in zip(*histograms, strict=True)]


def system_row(name: str, reports: Sequence[ClientReport]) -> dict[str, object]:
    """The JSON row of one system: accuracy over all scored objects of all runs (weighted by
    objects), time percentiles as the median of the runs' percentiles, byte and offload sums;
    ``iou_histogram`` summed over runs, ``resources`` one series per run."""
    scored = sum(r.objects_scored for r in reports)

    def weighted(field: str) -> float:
        if scored == 0:
            return math.nan
        return (
            sum(getattr(r, field) * r.objects_scored for r in reports if r.objects_scored) / scored
        )

    row: dict[str, object] = {
        "name": name,
        "mean_iou": weighted("mean_iou"),
        "false_rate_05": weighted("false_rate_05"),
        "false_rate_075": weighted("false_rate_075"),
        "device_ms_p50": _median([r.device_ms_p50 for r in reports]),
        "device_ms_p95": _median([r.device_ms_p95 for r in reports]),
        "mask_age_ms_p50": _median([r.mask_age_ms_p50 for r in reports]),
        "mask_age_ms_p95": _median([r.mask_age_ms_p95 for r in reports]),
        "rtt_ms_p50": _median([r.rtt_ms_p50 for r in reports]),
        "fps": statistics.fmean(r.fps for r in reports),
        "offloads": sum(r.offloads_answered for r in reports),
        "errors": sum(r.offloads_failed for r in reports),
        "bytes_up": sum(r.bytes_up for r in reports),
        "bytes_down": sum(r.bytes_down for r in reports),
        "objects_scored": scored,
        "runs": len(reports),
        "iou_histogram": summed_histogram(reports),
        "resources": [dict(r.resources) for r in reports],
    }
    return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in row.items()}


def eval_document(config: EvalConfig, rows: Sequence[dict[str, object]]) -> dict[str, object]:
    """The eval JSON: ``{"systems": rows, "config": config.to_dict()}``."""
    return {"systems": list(rows), "config": config.to_dict()}


def summary_line(row: dict[str, object]) -> str:
    """One system's result in words, for the terminal."""

    def number(key: str, digits: int) -> str:
        value = row.get(key)
        return "-" if value is None else f"{value:.{digits}f}"

    return (
        f"{row['name']:>16}  IoU {number('mean_iou', 3)}  "
        f"false@0.75 {number('false_rate_075', 3)}  "
        f"device ms p50 {number('device_ms_p50', 1)}  age ms p50 {number('mask_age_ms_p50', 0)}"
    )
