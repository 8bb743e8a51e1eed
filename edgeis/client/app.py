"""``edgeis-client``: one device against the edge.

    edgeis-client [--config deploy/client.toml] [--source synthetic:medium] [--seconds 30]
                  [--connect tcp/EDGE:7447] [--network lte] [--video out.mp4] [--json out.json]
                  [--tracker edgeis] [--policy keyframe] [--codec jpeg-tiles] [--max-in-flight 1]
                  [--on-device oracle|maskrcnn [--on-device-ms 400] [--on-device-weights PATH]]

While it runs, a status line every few seconds on stderr (``--quiet``: none); at the end, a
table of the device's report on stdout, and the report as JSON in ``--json PATH`` (``-``: JSON
on stdout instead of the table). SIGINT / SIGTERM end the run early: the report of the frames
so far is still written. ``--require-server`` exits 3 when no edge server is found.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import json
import logging
import math
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import zenoh

from edgeis.client.config import ClientConfig, load_client_config
from edgeis.client.device import DeviceClient
from edgeis.client.report import ClientReport
from edgeis.client.status import STATUS_PERIOD_S, endpoint_text, log_status, summary_table
from edgeis.configfile import require_file
from edgeis.configflags import add_config_flags, apply_flags
from edgeis.runtime import (
    CommandParser,
    add_watch_arguments,
    positive_float,
    run,
    setup_logging,
    show_status,
    zenoh_message,
)
from edgeis.transport import add_zenoh_arguments, zenoh_settings_from_args

NO_SERVER_EXIT = 3
status_log = logging.getLogger("edgeis.status")


class NoServer(Exception):
    """``--require-server`` and no edge server was found within the wait."""


def build_parser() -> argparse.ArgumentParser:
    """The client's flags: --config, the run's own (--seconds, --json, --require-server), one per
    ClientConfig field (``edgeis.configflags``), what it shows while it runs, and the zenoh
    session's."""
    parser = CommandParser(prog="edgeis-client", description=__doc__.split("\n")[0])
    parser.add_argument("--config", type=Path, help="client TOML config (flags override it)")
    parser.add_argument(
        "--seconds", type=positive_float, default=30.0,
        help="how long to run (s; default: %(default)s)",
    )  # fmt: skip
    parser.add_argument(
        "--require-server", action="store_true",
        help=f"exit {NO_SERVER_EXIT} when no edge server is found in the wait (default: track "
        "locally without one)",
    )  # fmt: skip
    parser.add_argument(
        "--json", type=Path, metavar="PATH",
        help="write the report as JSON to PATH ('-': on stdout, instead of the table); {time} "
        "in PATH becomes the run's UTC start time (one file per run)",
    )  # fmt: skip
    add_watch_arguments(parser, log_level="warning", status_period_s=STATUS_PERIOD_S)
    add_config_flags(parser, ClientConfig)
    add_zenoh_arguments(parser)
    return parser


def config_from_args(args: argparse.Namespace) -> ClientConfig:
    """The TOML config (or defaults) overridden by the flags that were given."""
    require_file(args.zenoh_config, "--zenoh-config")
    config = load_client_config(args.config) if args.config else ClientConfig()
    config = apply_flags(config, args)
    return dataclasses.replace(config, zenoh=zenoh_settings_from_args(args, config.zenoh))


def run_path(path: Path, started: time.struct_time) -> Path:
    """``path`` with ``{time}`` replaced by ``started`` as UTC ``YYYYmmddTHHMMSSZ``."""
    return Path(str(path).replace("{time}", time.strftime("%Y%m%dT%H%M%SZ", started)))


def report_json(report: ClientReport) -> str:
    """The report as JSON, with NaN written as null."""
    data = {
        k: (None if isinstance(v, float) and math.isnan(v) else v)
        for k, v in report.to_dict().items()
    }
    return json.dumps(data, indent=2)


async def _watch_for_server(client: DeviceClient) -> None:
    """Raise NoServer once the device has wanted to send with no server known (its start-up
    wait for one is over then) before any answer came."""
    recorder = client.recorder
    while not (recorder.no_server > 0 and not recorder.server_id):
        await asyncio.sleep(0.1)
    raise NoServer(
        f"no edge server found on {endpoint_text(client.config)} within "
        f"{client.config.server_wait_s:g} s (--server-wait)"
    )


async def run_device(
    config: ClientConfig, seconds: float, *, status_period_s: float | None,
    require_server: bool,
) -> tuple[ClientReport, bool]:  # fmt: skip
    """Run one device; its report and whether a signal (SIGINT, SIGTERM) ended it early (the
    report then covers the frames processed until the signal)."""
    client = DeviceClient(config)
    if config.on_device is None:
        status_log.info(
            "%s: looking for an edge server on %s (up to %g s)",
            config.client_id, endpoint_text(config), config.server_wait_s,
        )  # fmt: skip
    loop = asyncio.get_running_loop()
    main = asyncio.ensure_future(client.run(seconds))
    interrupted = False

    def on_signal() -> None:
        nonlocal interrupted
        interrupted = True
        main.cancel()

    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, on_signal)
    helpers = []
    if status_period_s is not None:
        helpers.append(asyncio.ensure_future(log_status(config, client.recorder, status_period_s)))
    watcher = asyncio.ensure_future(_watch_for_server(client)) if require_server else None
    try:
        waiting = {main} | ({watcher} if watcher is not None else set())
        await asyncio.wait(waiting, return_when=asyncio.FIRST_COMPLETED)
        if watcher is not None and watcher.done() and not main.done():
            main.cancel()
            await asyncio.gather(main, return_exceptions=True)
            watcher.result()  # raises NoServer
        try:
            return await main, False
        except asyncio.CancelledError:
            if not interrupted:
                raise
        frames = client.recorder.frames
        elapsed = loop.time() - client.capture_time(0) if frames else 0.0
        return client.recorder.report(round(elapsed, 3)), True
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(sig)
        for task in (*helpers, *([watcher] if watcher is not None else [])):
            task.cancel()


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    setup_logging(args.log_level)
    show_status(args.quiet)
    started = time.gmtime()
    try:
        config = config_from_args(args)
        report, interrupted = run(
            run_device(
                config, args.seconds, require_server=args.require_server,
                status_period_s=None if args.quiet else args.status_every,
            )
        )  # fmt: skip
    except NoServer as error:
        print(f"edgeis-client: {error}", file=sys.stderr)
        return NO_SERVER_EXIT
    except (ValueError, OSError) as error:
        print(f"edgeis-client: {error}", file=sys.stderr)
        return 2
    except zenoh.ZError as error:
        print(f"edgeis-client: cannot open the zenoh session: {zenoh_message(error)}",
              file=sys.stderr)  # fmt: skip
        return 2
    except KeyboardInterrupt:  # before the run's signal handlers (opening the source)
        print("edgeis-client: interrupted before the run started; no report", file=sys.stderr)
        return 130
    if interrupted:
        print(f"edgeis-client: stopped after {report.seconds:.1f} s; the report covers the "
              f"{report.frames} frames so far", file=sys.stderr)  # fmt: skip
    if config.on_device is None and report.offloads_answered == 0:
        print(f"edgeis-client: no edge server answered during the run (looked on "
              f"{endpoint_text(config)})", file=sys.stderr)  # fmt: skip
    text = report_json(report)
    if args.json is not None and str(args.json) == "-":
        print(text)
        return 0
    if args.json is not None:
        run_path(args.json, started).write_text(text + "\n")
    print(summary_table(report))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
