"""``edgeis-client``: one device against the edge.

    edgeis-client [--config deploy/client.toml] [--source synthetic:medium] [--seconds 30]
                  [--connect tcp/EDGE:7447] [--network lte] [--video out.mp4] [--json out.json]
                  [--tracker edgeis] [--policy keyframe] [--codec jpeg-tiles] [--max-in-flight 1]
                  [--on-device oracle|maskrcnn [--on-device-ms 400] [--on-device-weights PATH]]

Writes the device's report as one JSON object to --json PATH, or prints it.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path

from edgeis.client.config import ENCODER_NAMES, ClientConfig, load_client_config
from edgeis.client.device import DeviceClient
from edgeis.client.policy import POLICIES
from edgeis.client.report import ClientReport
from edgeis.client.tracker import TRACKERS
from edgeis.runtime import run, setup_logging
from edgeis.server.config import SegmenterConfig
from edgeis.transport import add_zenoh_arguments, zenoh_settings_from_args


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="edgeis-client", description=__doc__.split("\n")[0])
    parser.add_argument("--config", type=Path, help="client TOML config (flags override it)")
    parser.add_argument("--client-id")
    parser.add_argument(
        "--source", help="synthetic:PRESET | davis:ROOT:SEQ | folder:DIR | video:PATH"
    )
    parser.add_argument("--seconds", type=float, default=30.0, help="how long to run (s)")
    parser.add_argument("--fps", type=float, help="capture rate (default: the source's)")
    parser.add_argument("--server-id", help="use this edge server instead of choosing by load")
    parser.add_argument("--tracker", choices=TRACKERS)
    parser.add_argument(
        "--policy", choices=POLICIES, help="when frames are sent (knobs: [keyframe] in --config)"
    )
    parser.add_argument(
        "--codec", choices=ENCODER_NAMES, help="frame encoder (knobs: [encoding] in --config)"
    )
    parser.add_argument("--max-in-flight", type=int, help="requests outstanding at most (K)")
    parser.add_argument(
        "--timeout", type=float, dest="request_timeout_s", help="request timeout (s)"
    )
    parser.add_argument(
        "--server-wait",
        type=float,
        dest="server_wait_s",
        help="how long to wait for an edge server at start (s)",
    )
    parser.add_argument("--network-seed", type=int, help="seed of the emulated link")
    parser.add_argument("--jpeg-quality", type=int)
    parser.add_argument("--network", help="netem profile between device and edge (default none)")
    parser.add_argument("--video", type=Path, dest="video_out", help="write an overlay MP4")
    parser.add_argument("--png-dir", type=Path, help="write overlay PNGs into this folder")
    parser.add_argument("--json", type=Path, help="also write the report to this file")
    parser.add_argument(
        "--trace", type=Path, help="write one JSON line per frame and per edge result here"
    )
    parser.add_argument(
        "--on-device",
        choices=("oracle", "maskrcnn"),
        help="run this segmenter on the device instead of offloading (mobile-only)",
    )
    parser.add_argument(
        "--on-device-ms", type=float, default=0.0,
        help="--on-device oracle: modelled model time per frame (ms)",
    )  # fmt: skip
    parser.add_argument("--on-device-weights", type=Path, help="--on-device maskrcnn checkpoint")
    parser.add_argument(
        "--preload", action="store_true", default=None,
        help="read the run's frames into memory before it starts (as a camera delivers them "
        "for free; a synthetic frame otherwise costs the device ~17 ms to render)",
    )  # fmt: skip
    parser.add_argument("--log-level", default="warning")
    add_zenoh_arguments(parser)
    return parser


def config_from_args(args: argparse.Namespace) -> ClientConfig:
    """The TOML config (or defaults) overridden by the flags that were given."""
    config = load_client_config(args.config) if args.config else ClientConfig()
    names = (
        "client_id",
        "source",
        "fps",
        "server_id",
        "tracker",
        "policy",
        "codec",
        "max_in_flight",
        "request_timeout_s",
        "server_wait_s",
        "jpeg_quality",
        "network",
        "network_seed",
        "video_out",
        "png_dir",
        "preload",
        "trace",
    )
    changes = {n: getattr(args, n) for n in names if getattr(args, n) is not None}
    if args.on_device is not None:
        changes["on_device"] = SegmenterConfig(
            name=args.on_device, weights=args.on_device_weights,
            oracle_per_image_ms=args.on_device_ms,
        )  # fmt: skip
    return dataclasses.replace(
        config, zenoh=zenoh_settings_from_args(args, config.zenoh), **changes
    )


def report_json(report: ClientReport) -> str:
    """The report as JSON, with NaN written as null."""
    data = {
        k: (None if isinstance(v, float) and math.isnan(v) else v)
        for k, v in report.to_dict().items()
    }
    return json.dumps(data, indent=2)


async def _run(config: ClientConfig, seconds: float) -> ClientReport:
    return await DeviceClient(config).run(seconds)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    setup_logging(args.log_level)
    try:
        config = config_from_args(args)
        report = run(_run(config, args.seconds))
    except (ValueError, OSError) as error:
        print(f"edgeis-client: {error}", file=sys.stderr)
        return 2
    text = report_json(report)
    if args.json:
        args.json.write_text(text + "\n")
    else:
        print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
