"""``edgeis-server``: the edge segmentation daemon.

    edgeis-server [--config deploy/server.toml] [--segmenter oracle|maskrcnn --weights PATH]
                  [--listen tcp/0.0.0.0:7447] [--max-batch 4] [--max-wait-ms 5]
                  [--metrics-port 9464] [--rate-limit 60] [--log-json] ...

Settings come from the TOML file, then flags override them. SIGINT / SIGTERM shut down cleanly:
liveliness is withdrawn, pending requests are answered UNAVAILABLE, zenoh is closed.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import logging
from collections.abc import Sequence
from pathlib import Path

from edgeis.runtime import run, setup_logging, stop_on_signals
from edgeis.server.config import SEGMENTERS, ServerConfig, load_server_config
from edgeis.server.segmenters import build_segmenter
from edgeis.server.service import SegmentationServer
from edgeis.transport import add_zenoh_arguments, zenoh_settings_from_args

log = logging.getLogger("edgeis.server")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="edgeis-server", description=__doc__.split("\n")[0])
    parser.add_argument("--config", type=Path, help="server TOML config (flags override it)")
    parser.add_argument("--server-id", help="server name used in key expressions")
    parser.add_argument("--segmenter", choices=SEGMENTERS)
    parser.add_argument("--weights", type=Path, help="Mask R-CNN checkpoint file")
    parser.add_argument("--arch", help="Mask R-CNN architecture")
    parser.add_argument("--device", help="torch device, e.g. cpu or cuda")
    parser.add_argument(
        "--torch-threads", type=int, help="CPU threads of the model (default: torch's choice)"
    )
    parser.add_argument("--half", action=argparse.BooleanOptionalAction, default=None)
    parser.add_argument(
        "--backbone-bf16",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="run the backbone in bfloat16 (for CPUs with AMX / AVX512-BF16, recent GPUs)",
    )
    parser.add_argument("--min-size", type=int, help="model resize, short side px (checkpoint's)")
    parser.add_argument("--max-size", type=int, help="model resize, long side px (checkpoint's)")
    parser.add_argument(
        "--accelerate",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="use the devices' priors: anchor placement and RoI pruning (paper IV)",
    )
    parser.add_argument("--oracle-latency-ms", type=float, help="oracle's modelled ms per batch")
    parser.add_argument("--oracle-per-image-ms", type=float, help="oracle's modelled ms per frame")
    parser.add_argument("--max-batch", type=int)
    parser.add_argument("--max-wait-ms", type=float)
    parser.add_argument("--queue-capacity", type=int)
    parser.add_argument(
        "--rate-limit", type=float, metavar="PER_S", help="requests/s per client id (0 = off)"
    )
    parser.add_argument(
        "--metrics-port", type=int, metavar="PORT", help="serve Prometheus metrics on this port"
    )
    parser.add_argument("--metrics-host", help="address of the metrics endpoint (127.0.0.1)")
    parser.add_argument("--log-level", default="info")
    parser.add_argument("--log-json", action="store_true", help="one JSON object per log line")
    add_zenoh_arguments(parser)
    return parser


def config_from_args(args: argparse.Namespace) -> ServerConfig:
    """The TOML config (or defaults) overridden by the flags that were given."""
    config = load_server_config(args.config) if args.config else ServerConfig()
    seg_changes = {
        name: value
        for name, value in {
            "name": args.segmenter,
            "weights": args.weights,
            "arch": args.arch,
            "device": args.device,
            "torch_threads": args.torch_threads,
            "half": args.half,
            "backbone_bf16": args.backbone_bf16,
            "min_size": args.min_size,
            "max_size": args.max_size,
            "accelerate": args.accelerate,
            "oracle_latency_ms": args.oracle_latency_ms,
            "oracle_per_image_ms": args.oracle_per_image_ms,
        }.items()
        if value is not None
    }
    top_changes = {
        name: value
        for name, value in {
            "server_id": args.server_id,
            "max_batch": args.max_batch,
            "max_wait_ms": args.max_wait_ms,
            "queue_capacity": args.queue_capacity,
            "metrics_port": args.metrics_port,
            "metrics_host": args.metrics_host,
        }.items()
        if value is not None
    }
    if args.rate_limit is not None:
        top_changes["rate_limit_per_s"] = args.rate_limit or None
    return dataclasses.replace(
        config,
        segmenter=dataclasses.replace(config.segmenter, **seg_changes),
        zenoh=zenoh_settings_from_args(args, config.zenoh),
        **top_changes,
    )


async def serve(config: ServerConfig) -> None:
    """Run the server until SIGINT or SIGTERM."""
    segmenter = await asyncio.to_thread(build_segmenter, config.segmenter)
    stop = asyncio.Event()
    stop_on_signals(stop)
    async with SegmentationServer(config, segmenter):
        await stop.wait()
        log.info("signal received, shutting down")


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    setup_logging(args.log_level, json_lines=args.log_json)
    try:
        config = config_from_args(args)
    except (ValueError, OSError) as error:
        parser.error(str(error))
    try:
        run(serve(config))
    except (OSError, ValueError) as error:  # unreadable weights, a mismatched checkpoint, a
        log.error("cannot start: %s", error)  # metrics port in use
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
