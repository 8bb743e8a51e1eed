"""Server configuration as data: a TOML file (see deploy/server.toml) overridable by flags."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from edgeis.configfile import load_config
from edgeis.protocol import MAX_MESSAGE_BYTES, validate_name
from edgeis.protocol.limits import MAX_BATCH, MAX_IMAGE_SIDE
from edgeis.server.models.resize import MIN_RESIZE_PX
from edgeis.server.scheduling import ORDERS as SCHEDULING_ORDERS
from edgeis.server.search import FullSearchConfig
from edgeis.transport import ZenohSettings

SEGMENTERS = ("oracle", "maskrcnn")


@dataclass(frozen=True, kw_only=True)
class SegmenterConfig:
    """Which segmenter serves and its options.

    name: "maskrcnn" (the default) or "oracle" (ground truth of the named dataset frame).
    weights: Mask R-CNN checkpoint path; None = the model bundled with the package
    (``edgeis/server/weights/compact-fpn.pt``). arch: Mask R-CNN architecture (None = the one the
    checkpoint names). device: torch device. half: fp16 on CUDA. backbone_bf16: the backbone in
    bfloat16, the rest in full precision; None: where the hardware has bfloat16 arithmetic
    (CPUs with AMX or AVX512-BF16, CUDA compute 8.0+; ``edgeis.server.hardware``), and not with
    half. score_threshold: detections
    below it are dropped. min_size / max_size: the model's internal resize of a frame's short /
    long side (pixels; None = the checkpoint's). accelerate: use the devices' priors (paper IV).
    torch_threads: CPU threads of the model process (None = torch's default, every core).
    oracle_latency_ms / oracle_per_image_ms: the oracle's modelled latency per batch / per frame.
    oracle_class_names: class names the oracle reports (those of the synthetic scenes by default).
    oracle_cache_bytes: memory the oracle's open sources may hold (their arrays), bytes; past it
    the least recently used ones are closed.
    """

    name: str = "maskrcnn"
    weights: Path | None = None
    arch: str | None = None
    device: str = "cpu"
    half: bool = False
    backbone_bf16: bool | None = None
    score_threshold: float = 0.5
    min_size: int | None = None
    max_size: int | None = None
    accelerate: bool = False
    torch_threads: int | None = None
    oracle_latency_ms: float = 0.0
    oracle_per_image_ms: float = 0.0
    oracle_class_names: tuple[str, ...] = ("background", "box", "cylinder", "pipe", "tank")
    oracle_cache_bytes: int = 512 * 1024 * 1024

    def __post_init__(self) -> None:
        if self.oracle_cache_bytes < 1:
            raise ValueError(f"oracle_cache_bytes must be >= 1, got {self.oracle_cache_bytes}")
        if self.name not in SEGMENTERS:
            raise ValueError(f"unknown segmenter {self.name!r}; known: {SEGMENTERS}")
        if self.half and self.backbone_bf16:
            raise ValueError("half and backbone_bf16 exclude each other: choose one precision")
        if self.torch_threads is not None and self.torch_threads < 1:
            raise ValueError(f"torch_threads must be >= 1, got {self.torch_threads}")
        for name in ("min_size", "max_size"):
            value = getattr(self, name)
            if value is not None and value < MIN_RESIZE_PX:
                raise ValueError(f"{name} must be >= {MIN_RESIZE_PX} pixels, got {value}")
        low, high = self.min_size, self.max_size
        if low is not None and high is not None and high < low:
            raise ValueError(f"max_size {self.max_size} is below min_size {self.min_size}")


@dataclass(frozen=True, kw_only=True)
class ServerConfig:
    """Edge server settings.

    server_id: name in key expressions (1..64 of [A-Za-z0-9_.-]).
    queue_capacity: requests waiting for the model beyond which RESOURCE_EXHAUSTED is returned.
    max_batch: most requests per model call. max_wait_ms: how long the batcher waits for a batch
    to fill after its first request. scheduling: which waiting request the model runs next,
    "arrival" (first come, first served) or "need" (the clients whose newest result is oldest
    first; ``edgeis.server.scheduling``). max_request_bytes: largest encoded request accepted.
    max_image_width / max_image_height: largest frame accepted, pixels.
    stats_period_s: how often Stats are published. contour_epsilon_px: Douglas-Peucker tolerance
    of the contours in replies.
    rate_limit_per_s / rate_limit_burst: requests a second each client id may make on average /
    at once (None: no limit); over it, RESOURCE_EXHAUSTED. max_pending_queries /
    max_pending_bytes: queries accepted but not yet answered, and their payload bytes, beyond
    which new ones are refused at once, in zenoh's callback (bounds the server's memory under a
    flood). max_pending_per_client: unanswered queries of one request-key identity (so one
    flooding client cannot take every pending slot from the others). max_inflight_per_client:
    Infers of one identity being decoded, queued for the model or run at once.
    new_clients_per_s / new_clients_burst: Hellos a second, server-wide, from identities the
    server does not know yet (see ``admission``).
    decode_workers / decode_queue: images decoded at once / waiting to be (``decodepool``).
    decode_deadline_ms: the longest one image's decode may take before it is abandoned.
    decode_pixels_per_s / decode_pixels_burst: each identity's decode budget, pixel-scans a
    second and at once (None: no budget; see ``imageguard``).
    allowed_source_refs: prefixes a request's source_ref must start with; empty (the default):
    no request may name a source, so the oracle serves nothing. A prefix is a path for folder,
    video, davis and kitti sources: a ref with ".." is refused. metrics_host / metrics_port:
    Prometheus endpoint (port None: off, 0: a free port).
    calibrate_batch: with a model to serve, time it at start-up in batches of 1, 2, 4, ...
    up to max_batch and serve with the fastest (``edgeis.server.hardware``); off: max_batch as
    set (for tests: no start-up measurement). calibration_file: where the measurements are
    cached, keyed by model, device and threads (None: $XDG_CACHE_HOME/edgeis/...).
    full_search_every / full_search_min_coverage: with an accelerated segmenter, at least every
    K-th request of a client searches the whole frame (0: only when asked or for coverage), and
    so does one whose regions cover less than that share of the frame (``edgeis.server.search``).
    """

    server_id: str = "edge-0"
    zenoh: ZenohSettings = field(default_factory=ZenohSettings.for_server)
    segmenter: SegmenterConfig = field(default_factory=SegmenterConfig)
    queue_capacity: int = 32
    max_batch: int = 4
    max_wait_ms: float = 5.0
    scheduling: str = "need"
    max_request_bytes: int = MAX_MESSAGE_BYTES
    max_image_width: int = 1920
    max_image_height: int = 1080
    stats_period_s: float = 1.0
    contour_epsilon_px: float = 1.0
    rate_limit_per_s: float | None = 60.0
    rate_limit_burst: float = 30.0
    max_pending_queries: int = 1024
    max_pending_bytes: int = 256 * 1024 * 1024
    max_pending_per_client: int = 64
    max_inflight_per_client: int = 8
    new_clients_per_s: float = 20.0
    new_clients_burst: float = 64.0
    decode_workers: int = 2
    decode_queue: int = 16
    decode_deadline_ms: float = 500.0
    decode_pixels_per_s: float | None = 1920 * 1080 * 60.0
    decode_pixels_burst: float = 1920 * 1080 * 64.0
    allowed_source_refs: tuple[str, ...] = ()
    metrics_host: str = "127.0.0.1"
    metrics_port: int | None = None
    calibrate_batch: bool = True
    calibration_file: Path | None = None
    full_search_every: int = FullSearchConfig().every
    full_search_min_coverage: float = FullSearchConfig().min_coverage

    def __post_init__(self) -> None:
        validate_name("server_id", self.server_id)
        _ = self.full_search  # raises ValueError for bad full-search settings
        if self.queue_capacity < 1:
            raise ValueError(f"queue_capacity must be >= 1, got {self.queue_capacity}")
        if not 1 <= self.max_batch <= MAX_BATCH:
            raise ValueError(f"max_batch must be 1..{MAX_BATCH}, got {self.max_batch}")
        if self.scheduling not in SCHEDULING_ORDERS:
            raise ValueError(
                f"scheduling must be one of {SCHEDULING_ORDERS}, got {self.scheduling!r}"
            )
        for name in ("max_image_width", "max_image_height"):  # both go out in HelloReply
            if not 1 <= getattr(self, name) <= MAX_IMAGE_SIDE:
                raise ValueError(f"{name} must be 1..{MAX_IMAGE_SIDE}, got {getattr(self, name)}")
        if self.max_wait_ms < 0 or self.stats_period_s <= 0 or self.contour_epsilon_px < 0:
            raise ValueError("max_wait_ms, contour_epsilon_px must be >= 0; stats_period_s > 0")
        if not 1 <= self.max_request_bytes <= MAX_MESSAGE_BYTES:
            raise ValueError(f"max_request_bytes must be 1..{MAX_MESSAGE_BYTES}")
        if self.rate_limit_per_s is not None and self.rate_limit_per_s <= 0:
            raise ValueError("rate_limit_per_s must be > 0 (or None for no limit)")
        if self.rate_limit_burst < 1 or self.max_pending_queries < 1:
            raise ValueError("rate_limit_burst and max_pending_queries must be >= 1")
        if self.max_pending_bytes < self.max_request_bytes:
            raise ValueError("max_pending_bytes must be >= max_request_bytes")
        if min(self.max_pending_per_client, self.max_inflight_per_client, self.decode_workers) < 1:
            raise ValueError(
                "max_pending_per_client, max_inflight_per_client and decode_workers must be >= 1"
            )
        if self.decode_queue < 0:
            raise ValueError(f"decode_queue must be >= 0, got {self.decode_queue}")
        if self.new_clients_per_s <= 0 or self.new_clients_burst < 1:
            raise ValueError("new_clients_per_s must be > 0 and new_clients_burst >= 1")
        if self.decode_deadline_ms <= 0:
            raise ValueError(f"decode_deadline_ms must be > 0, got {self.decode_deadline_ms}")
        if self.decode_pixels_per_s is not None and (
            self.decode_pixels_per_s <= 0 or self.decode_pixels_burst < 1
        ):
            raise ValueError("decode_pixels_per_s must be > 0 and decode_pixels_burst >= 1")
        if not isinstance(self.allowed_source_refs, tuple):
            raise ValueError("allowed_source_refs must be a list of prefixes")
        if self.metrics_port is not None and not 0 <= self.metrics_port <= 65535:
            raise ValueError(f"metrics_port must be 0..65535, got {self.metrics_port}")

    @property
    def full_search(self) -> FullSearchConfig:
        """The full-search settings (``edgeis.server.search``)."""
        return FullSearchConfig(
            every=self.full_search_every, min_coverage=self.full_search_min_coverage
        )


def _known(cls: type, table: Mapping[str, Any], where: str) -> dict[str, Any]:
    names = {f.name for f in fields(cls)}
    unknown = set(table) - names
    if unknown:
        raise ValueError(f"unknown keys in {where}: {sorted(unknown)}; known: {sorted(names)}")
    return dict(table)


def segmenter_config_from_mapping(
    table: Mapping[str, Any], where: str = "[segmenter]"
) -> SegmenterConfig:
    """Build a SegmenterConfig from a parsed TOML table (``where`` names it in errors)."""
    seg = _known(SegmenterConfig, table, where)
    if "weights" in seg:
        seg["weights"] = Path(seg["weights"])
    if "oracle_class_names" in seg:
        seg["oracle_class_names"] = tuple(seg["oracle_class_names"])
    return SegmenterConfig(**seg)


def server_config_from_mapping(data: Mapping[str, Any]) -> ServerConfig:
    """Build a ServerConfig from a parsed TOML document (tables [zenoh] and [segmenter])."""
    top = _known(ServerConfig, data, "the server config")
    if "zenoh" in top:
        top["zenoh"] = ZenohSettings.from_mapping(top["zenoh"])
    if "segmenter" in top:
        top["segmenter"] = segmenter_config_from_mapping(top["segmenter"], "[segmenter]")
    if top.get("rate_limit_per_s") == 0:  # TOML has no None: 0 turns the limit off
        top["rate_limit_per_s"] = None
    if top.get("decode_pixels_per_s") == 0:  # as rate_limit_per_s: 0 turns the budget off
        top["decode_pixels_per_s"] = None
    if "calibration_file" in top:
        top["calibration_file"] = Path(top["calibration_file"])
    if "allowed_source_refs" in top:
        top["allowed_source_refs"] = tuple(top["allowed_source_refs"])
    return ServerConfig(**top)


def load_server_config(path: Path) -> ServerConfig:
    """Read a ServerConfig from a TOML file; ConfigError (a ValueError) naming the file and the
    key for a bad one."""
    return load_config(path, ServerConfig, server_config_from_mapping)
