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
import sys
from collections.abc import Sequence
from pathlib import Path

import zenoh

from edgeis.configfile import default_text, require_file
from edgeis.runtime import (
    add_watch_arguments,
    run,
    setup_logging,
    show_status,
    stop_on_signals,
    zenoh_message,
)
from edgeis.server.arenas import limit_malloc_arenas
from edgeis.server.config import SEGMENTERS, SegmenterConfig, ServerConfig, load_server_config
from edgeis.server.hardware import pick_batch
from edgeis.server.segmenters import build_segmenter
from edgeis.server.service import SegmentationServer
from edgeis.server.status import STATUS_PERIOD_S, log_status
from edgeis.transport import add_zenoh_arguments, zenoh_settings_from_args

log = logging.getLogger("edgeis.server")


def build_parser() -> argparse.ArgumentParser:
    S, G = ServerConfig, SegmenterConfig  # the defaults shown come from these
    parser = argparse.ArgumentParser(prog="edgeis-server", description=__doc__.split("\n")[0])
    parser.add_argument("--config", type=Path, help="server TOML config (flags override it)")
    parser.add_argument(
        "--server-id", help=f"server name used in key expressions {default_text(S, 'server_id')}"
    )
    parser.add_argument(
        "--segmenter", choices=SEGMENTERS, help=f"the model served {default_text(G, 'name')}"
    )
    parser.add_argument(
        "--weights", type=Path, help="Mask R-CNN checkpoint file (default: the bundled model)"
    )
    parser.add_argument("--arch", help="Mask R-CNN architecture (default: the checkpoint's)")
    parser.add_argument(
        "--device", help=f"torch device, e.g. cpu or cuda {default_text(G, 'device')}"
    )
    parser.add_argument(
        "--torch-threads", type=int, help="CPU threads of the model (default: torch's choice)"
    )
    parser.add_argument(
        "--half", action=argparse.BooleanOptionalAction, default=None,
        help="fp16 weights and activations on CUDA (default: off)",
    )  # fmt: skip
    parser.add_argument(
        "--backbone-bf16",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="run the backbone in bfloat16 (default: where the hardware has bfloat16 "
        "arithmetic: CPUs with AMX / AVX512-BF16, CUDA compute 8.0+)",
    )
    parser.add_argument(
        "--min-size", type=int, help="model resize, short side px (default: the checkpoint's)"
    )
    parser.add_argument(
        "--max-size", type=int, help="model resize, long side px (default: the checkpoint's)"
    )
    parser.add_argument(
        "--accelerate",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="use the devices' priors: anchor placement and RoI pruning (paper IV; default: off)",
    )
    parser.add_argument(
        "--oracle-latency-ms", type=float,
        help=f"oracle's modelled ms per batch {default_text(G, 'oracle_latency_ms')}",
    )  # fmt: skip
    parser.add_argument(
        "--oracle-per-image-ms", type=float,
        help=f"oracle's modelled ms per frame {default_text(G, 'oracle_per_image_ms')}",
    )  # fmt: skip
    parser.add_argument(
        "--max-batch", type=int, metavar="N",
        help=f"most requests per model call {default_text(S, 'max_batch')}",
    )  # fmt: skip
    parser.add_argument(
        "--calibrate-batch", action=argparse.BooleanOptionalAction, default=None,
        help="time the model at start-up and serve with the fastest batch size up to "
        "--max-batch (default: on; off: --max-batch as given)",
    )  # fmt: skip
    parser.add_argument(
        "--calibration-file", type=Path, metavar="PATH",
        help="where batch measurements are cached (default: $XDG_CACHE_HOME/edgeis/)",
    )  # fmt: skip
    parser.add_argument(
        "--max-wait-ms", type=float, metavar="MS",
        help="how long a batch waits to fill after its first request "
        f"{default_text(S, 'max_wait_ms', 'ms')}",
    )  # fmt: skip
    parser.add_argument(
        "--queue-capacity", type=int, metavar="N",
        help=f"requests that may wait for the model {default_text(S, 'queue_capacity')}",
    )  # fmt: skip
    parser.add_argument(
        "--rate-limit", type=float, metavar="PER_S",
        help=f"requests/s per client id, 0 = off {default_text(S, 'rate_limit_per_s')}",
    )  # fmt: skip
    parser.add_argument(
        "--allow-source", action="append", metavar="PREFIX",
        help="a source_ref prefix the oracle may open, e.g. synthetic: (repeatable; default: none)",
    )  # fmt: skip
    parser.add_argument(
        "--metrics-port", type=int, metavar="PORT",
        help="serve Prometheus metrics on this port (default: off; 0 = a free port)",
    )  # fmt: skip
    parser.add_argument(
        "--metrics-host", help=f"address of the metrics endpoint {default_text(S, 'metrics_host')}"
    )
    add_watch_arguments(parser, log_level="info", status_period_s=STATUS_PERIOD_S)
    parser.add_argument("--log-json", action="store_true", help="one JSON object per log line")
    add_zenoh_arguments(parser)
    return parser


def config_from_args(args: argparse.Namespace) -> ServerConfig:
    """The TOML config (or defaults) overridden by the flags that were given."""
    require_file(args.zenoh_config, "--zenoh-config")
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
            "calibrate_batch": args.calibrate_batch,
            "calibration_file": args.calibration_file,
            "max_wait_ms": args.max_wait_ms,
            "queue_capacity": args.queue_capacity,
            "metrics_port": args.metrics_port,
            "metrics_host": args.metrics_host,
        }.items()
        if value is not None
    }
    if args.rate_limit is not None:
        top_changes["rate_limit_per_s"] = args.rate_limit or None
    if args.allow_source:
        top_changes["allowed_source_refs"] = tuple(args.allow_source)
    return dataclasses.replace(
        config,
        segmenter=dataclasses.replace(config.segmenter, **seg_changes),
        zenoh=zenoh_settings_from_args(args, config.zenoh),
        **top_changes,
    )


async def serve(config: ServerConfig, *, status_period_s: float | None = STATUS_PERIOD_S) -> None:
    """Run the server until SIGINT or SIGTERM, logging a status line every
    ``status_period_s`` (None: never)."""
    segmenter = await asyncio.to_thread(build_segmenter, config.segmenter)
    choice = await asyncio.to_thread(pick_batch, segmenter, config)
    log.info("server %s: %s", config.server_id, choice.describe())
    config = dataclasses.replace(config, max_batch=choice.batch)
    stop = asyncio.Event()
    stop_on_signals(stop)
    async with SegmentationServer(config, segmenter, batch_source=choice.source) as server:
        ticker = None
        if status_period_s is not None:
            ticker = asyncio.create_task(log_status(server, status_period_s), name="status")
        try:
            await stop.wait()
            log.info("signal received, shutting down")
        finally:
            if ticker is not None:
                ticker.cancel()


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    setup_logging(args.log_level, json_lines=args.log_json)
    show_status(args.quiet)
    limit_malloc_arenas()  # see edgeis.server.arenas: a flood must not grow the heap per thread
    try:
        config = config_from_args(args)
    except (ValueError, OSError) as error:
        return fail(str(error))
    try:
        run(serve(config, status_period_s=None if args.quiet else args.status_every))
    except (OSError, ValueError) as error:  # unreadable weights, a mismatched checkpoint, a
        return fail(f"cannot start: {error}")  # metrics port in use
    except zenoh.ZError as error:  # a listen port in use, an endpoint zenoh cannot open
        return fail(f"cannot open the zenoh session: {zenoh_message(error)}")
    except KeyboardInterrupt:  # before the signal handlers are in place (loading the model)
        print("edgeis-server: interrupted while starting", file=sys.stderr)
        return 130
    return 0


def fail(message: str) -> int:
    """Say ``message`` on one line of stderr; the exit status of a user's mistake (2)."""
    print(f"edgeis-server: {message}", file=sys.stderr)
    return 2


if __name__ == "__main__":
    raise SystemExit(main())
