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

from edgeis.configfile import require_file
from edgeis.configflags import add_config_flags, apply_flags
from edgeis.runtime import (
    CommandParser,
    add_watch_arguments,
    run,
    setup_logging,
    show_status,
    stop_on_signals,
    zenoh_message,
)
from edgeis.server.arenas import limit_malloc_arenas
from edgeis.server.config import ServerConfig, load_server_config
from edgeis.server.hardware import BatchChoice, pick_batch
from edgeis.server.segmenters import Segmenter, build_segmenter
from edgeis.server.service import SegmentationServer
from edgeis.server.status import STATUS_PERIOD_S, log_status
from edgeis.transport import add_zenoh_arguments, zenoh_settings_from_args

log = logging.getLogger("edgeis.server")


def build_parser() -> argparse.ArgumentParser:
    """The daemon's flags: --config, one per ServerConfig field (``edgeis.configflags``), what
    it shows while it runs, and the zenoh session's."""
    parser = CommandParser(prog="edgeis-server", description=__doc__.split("\n")[0])
    parser.add_argument("--config", type=Path, help="server TOML config (flags override it)")
    add_watch_arguments(parser, log_level="info", status_period_s=STATUS_PERIOD_S)
    parser.add_argument("--log-json", action="store_true", help="one JSON object per log line")
    add_config_flags(parser, ServerConfig)
    add_zenoh_arguments(parser)
    return parser


def config_from_args(args: argparse.Namespace) -> ServerConfig:
    """The TOML config (or defaults) overridden by the flags that were given."""
    require_file(args.zenoh_config, "--zenoh-config")
    config = load_server_config(args.config) if args.config else ServerConfig()
    config = apply_flags(config, args)
    return dataclasses.replace(config, zenoh=zenoh_settings_from_args(args, config.zenoh))


def prepare(config: ServerConfig) -> tuple[Segmenter, BatchChoice]:
    """Load the model and choose the batch limit (measured, cached or configured). It runs on
    the main thread before the event loop: Ctrl-C interrupts it at once, where a worker thread
    would have to finish a calibration before the loop could shut down."""
    segmenter = build_segmenter(config.segmenter)
    choice = pick_batch(segmenter, config)
    log.info("server %s: %s", config.server_id, choice.describe())
    return segmenter, choice


async def serve(
    config: ServerConfig,
    segmenter: Segmenter,
    choice: BatchChoice,
    *,
    status_period_s: float | None = STATUS_PERIOD_S,
) -> None:
    """Serve ``segmenter`` (from ``prepare``) until SIGINT or SIGTERM, logging a status line
    every ``status_period_s`` (None: never)."""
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
        segmenter, choice = prepare(config)
        run(serve(config, segmenter, choice,
                  status_period_s=None if args.quiet else args.status_every))  # fmt: skip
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
