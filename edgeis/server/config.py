"""Server configuration as data: a TOML file (see deploy/server.toml) overridable by flags.

Each field declares its help, unit, bounds and flag once (``edgeis.configspec.setting``); the
TOML loader, the daemon's flags and ``docs/configuration.md`` are derived from them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from edgeis.configfile import config_from_mapping, load_config
from edgeis.configspec import check_settings, setting
from edgeis.protocol import MAX_MESSAGE_BYTES, validate_name
from edgeis.protocol.limits import MAX_BATCH, MAX_IMAGE_SIDE
from edgeis.server.models.settings import MaskRCNNConfig
from edgeis.server.scheduling import ORDERS as SCHEDULING_ORDERS
from edgeis.server.search import FullSearchConfig
from edgeis.transport import ZenohSettings

SEGMENTERS = ("oracle", "maskrcnn")


@dataclass(frozen=True, kw_only=True)
class SegmenterConfig(MaskRCNNConfig):
    """Which segmenter serves: Mask R-CNN, with the model keys of ``MaskRCNNConfig``, or the
    oracle (ground truth of the named dataset frame) with its own."""

    name: str = setting(
        "maskrcnn", choices=SEGMENTERS, flag="segmenter",
        help="the model served: the bundled Mask R-CNN (or --weights), or the oracle",
    )  # fmt: skip
    accelerate: bool = setting(
        True,
        help="use the devices' priors: anchor placement and RoI pruning (paper IV), with "
        "full-frame searches where their regions may miss an object (edgeis.server.search); "
        "off: the stock model on every frame",
    )
    backbone_bf16: bool | None = setting(
        None, default_words="where the hardware has bfloat16 arithmetic, not with half",
        help="the backbone in bfloat16, the rest in full precision (CPUs with AMX or "
        "AVX512-BF16, CUDA compute 8.0+: edgeis.server.hardware; exclusive with half)",
    )  # fmt: skip
    torch_threads: int | None = setting(
        None,
        min=1,
        default_words="torch's choice, every core",
        help="CPU threads of the model process",
    )
    oracle_latency_ms: float = setting(0.0, min=0, help="the oracle's modelled latency per batch")
    oracle_per_image_ms: float = setting(0.0, min=0, help="the oracle's modelled latency per frame")
    oracle_class_names: tuple[str, ...] = setting(
        ("background", "box", "cylinder", "pipe", "tank"), metavar="NAME",
        help="class names the oracle reports (those of the synthetic scenes by default)",
    )  # fmt: skip
    oracle_cache_bytes: int = setting(
        512 * 1024 * 1024, min=1,
        help="memory the oracle's open sources may hold (their arrays); past it the least "
        "recently used ones are closed",
    )  # fmt: skip


@dataclass(frozen=True, kw_only=True)
class ServerConfig:
    """Edge server settings."""

    server_id: str = setting(
        "edge-0", help="server name in key expressions (1..64 of [A-Za-z0-9_.-])"
    )
    zenoh: ZenohSettings = setting(
        factory=ZenohSettings.for_server, flag=None,
        default_words="a peer listening on tcp/127.0.0.1:7447",
        help="the zenoh session (flags: --mode, --connect, --listen, --zenoh-config)",
    )  # fmt: skip
    segmenter: SegmenterConfig = setting(factory=SegmenterConfig, help="the segmenter served")
    queue_capacity: int = setting(
        32, min=1, metavar="N",
        help="requests waiting for the model beyond which RESOURCE_EXHAUSTED is returned",
    )  # fmt: skip
    max_batch: int = setting(
        4, min=1, max=MAX_BATCH, metavar="N", help="most requests per model call"
    )
    max_wait_ms: float = setting(
        5.0, min=0, metavar="MS",
        help="how long a batch waits to fill after its first request",
    )  # fmt: skip
    scheduling: str = setting(
        "need", choices=SCHEDULING_ORDERS,
        help="which waiting request the model runs next: arrival (first come, first served) or "
        "need (the clients whose newest result is oldest first; edgeis.server.scheduling)",
    )  # fmt: skip
    max_request_bytes: int = setting(
        MAX_MESSAGE_BYTES, min=1, max=MAX_MESSAGE_BYTES, help="largest encoded request accepted"
    )
    max_image_width: int = setting(
        1920, min=1, max=MAX_IMAGE_SIDE, unit="px", help="widest frame accepted"
    )
    max_image_height: int = setting(
        1080, min=1, max=MAX_IMAGE_SIDE, unit="px", help="tallest frame accepted"
    )
    stats_period_s: float = setting(1.0, above=0, help="how often Stats are published")
    contour_epsilon_px: float = setting(
        1.0, min=0, help="Douglas-Peucker tolerance of the contours in replies"
    )
    rate_limit_per_s: float | None = setting(
        60.0, above=0, zero_is_none=True, unit="requests/s", flag="rate-limit",
        metavar="PER_S",
        help="requests a second each client id may make on average, 0 = no limit; over it, "
        "RESOURCE_EXHAUSTED",
    )  # fmt: skip
    rate_limit_burst: float = setting(
        30.0, min=1, unit="requests", help="requests each client id may make at once"
    )
    max_pending_queries: int = setting(
        1024, min=1,
        help="queries accepted but not yet answered beyond which new ones are refused at once, "
        "in zenoh's callback (bounds the server's memory under a flood)",
    )  # fmt: skip
    max_pending_bytes: int = setting(
        256 * 1024 * 1024, min=1,
        help="payload bytes of those queries beyond which new ones are refused at once "
        "(at least max_request_bytes)",
    )  # fmt: skip
    max_pending_per_client: int = setting(
        64, min=1,
        help="unanswered queries of one request-key identity (so one flooding client cannot "
        "take every pending slot from the others)",
    )  # fmt: skip
    max_inflight_per_client: int = setting(
        8, min=1, help="Infers of one identity being decoded, queued for the model or run at once"
    )
    new_clients_per_s: float = setting(
        20.0, above=0, unit="Hellos/s",
        help="Hellos a second, server-wide, from identities the server does not know yet "
        "(edgeis.server.admission)",
    )  # fmt: skip
    new_clients_burst: float = setting(64.0, min=1, unit="Hellos", help="such Hellos at once")
    decode_workers: int = setting(
        2, min=1, help="images decoded at once (edgeis.server.decodepool)"
    )
    decode_queue: int = setting(16, min=0, help="images waiting to be decoded")
    decode_deadline_ms: float = setting(
        500.0, above=0, help="the longest one image's decode may take before it is abandoned"
    )
    decode_pixels_per_s: float | None = setting(
        1920 * 1080 * 60.0, above=0, zero_is_none=True, unit="pixels/s",
        help="each identity's decode budget, pixel-scans a second, 0 = no budget "
        "(edgeis.server.imageguard)",
    )  # fmt: skip
    decode_pixels_burst: float = setting(
        1920 * 1080 * 64.0, min=1, unit="pixels", help="each identity's decode budget at once"
    )
    allowed_source_refs: tuple[str, ...] = setting(
        (), flag="allow-source", metavar="PREFIX",
        help="prefixes a request's source_ref must start with (repeatable); none: no request "
        "may name a source, so the oracle serves nothing. A prefix is a path for folder, "
        "video, davis and kitti sources: a ref with '..' is refused",
    )  # fmt: skip
    metrics_host: str = setting("127.0.0.1", help="address of the Prometheus endpoint")
    metrics_port: int | None = setting(
        None, min=0, max=65535, metavar="PORT", default_words="off",
        help="port of the Prometheus endpoint (0: a free port)",
    )  # fmt: skip
    calibrate_batch: bool = setting(
        True,
        help="with a model to serve, time it at start-up in batches of 1, 2, 4, ... up to "
        "max_batch and serve with the smallest within 5% of the fastest "
        "(edgeis.server.hardware); off: max_batch as set",
    )
    calibration_file: Path | None = setting(
        None, default_words="$XDG_CACHE_HOME/edgeis/", metavar="PATH",
        help="where the batch measurements are cached, keyed by model, device and threads",
    )  # fmt: skip
    full_search_every: int = setting(
        FullSearchConfig().every, min=0,
        help="with an accelerated segmenter, at least every K-th request of a client searches "
        "the whole frame (0: only when asked or for coverage; 1 is refused: it would never "
        "accelerate; edgeis.server.search)",
    )  # fmt: skip
    full_search_min_coverage: float = setting(
        FullSearchConfig().min_coverage, min=0, max=1,
        help="a request whose regions cover less than this share of the frame searches the "
        "whole frame (0: any)",
    )  # fmt: skip

    def __post_init__(self) -> None:
        check_settings(self)
        validate_name("server_id", self.server_id)
        if self.full_search_every == 1:
            raise ValueError("full_search_every must be 0 (off) or >= 2 (1 would never accelerate)")
        if self.max_pending_bytes < self.max_request_bytes:
            raise ValueError("max_pending_bytes must be >= max_request_bytes")
        if not isinstance(self.allowed_source_refs, tuple):
            raise ValueError("allowed_source_refs must be a list of prefixes")

    @property
    def full_search(self) -> FullSearchConfig:
        """The full-search settings (``edgeis.server.search``)."""
        return FullSearchConfig(
            every=self.full_search_every, min_coverage=self.full_search_min_coverage
        )


def server_config_from_mapping(data: Mapping[str, Any]) -> ServerConfig:
    """A ServerConfig from a parsed TOML document (tables [zenoh] and [segmenter])."""
    return config_from_mapping(ServerConfig, data)


def load_server_config(path: Path) -> ServerConfig:
    """Read a ServerConfig from a TOML file; ConfigError (a ValueError) naming the file and the
    key for a bad one."""
    return load_config(path, ServerConfig)
