"""``edgeis demo``: an edge server and N devices on loopback over real zenoh, one table out.

Every party is its own process, as in a deployment: the real ``edgeis-server`` daemon, and one
``edgeis-client`` per device, each with its own zenoh session and synthetic scene (seed = device
number), connecting to the server's endpoint. Each device writes its report as JSON; the demo
collects them into one table.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

from edgeis.client.report import ClientReport
from edgeis.datasets.synthetic.scene import PRESETS
from edgeis.datasets.synthetic.source import lasting
from edgeis.netem.profiles import PROFILE_NAMES
from edgeis.processes import (
    device_command,
    free_port,
    require_free_port,
    run_device_processes,
    start_server,
    stop_process,
    trace_flags,
)

COLUMNS = (
    ("client", "client_id", "{}"),
    ("frames", "frames", "{}"),
    ("fps", "fps", "{:.1f}"),
    ("offloads", "offloads_answered", "{}"),
    ("rtt ms p50", "rtt_ms_p50", "{:.1f}"),
    ("mean IoU", "mean_iou", "{:.3f}"),
    ("first mask s", "first_mask_s", "{:.2f}"),
    ("IoU from it", "mean_iou_after_first_mask", "{:.3f}"),
    ("false@0.75", "false_rate_075", "{:.3f}"),
    ("bytes up", "bytes_up", "{}"),
    ("bytes down", "bytes_down", "{}"),
)


def add_demo_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--clients", type=int, default=2, help="devices to run (default: %(default)s)"
    )
    parser.add_argument(
        "--seconds", type=float, default=10.0, help="run time per device (s; default: %(default)s)"
    )
    parser.add_argument(
        "--preset", default="medium", choices=tuple(PRESETS),
        help="synthetic scene preset (default: %(default)s)",
    )  # fmt: skip
    parser.add_argument(
        "--segmenter", choices=("maskrcnn", "oracle"), default="maskrcnn",
        help="the edge's model: the bundled Mask R-CNN (default) or the ground-truth oracle",
    )  # fmt: skip
    parser.add_argument(
        "--weights", type=Path, help="Mask R-CNN checkpoint (default: the bundled model)"
    )
    parser.add_argument(
        "--backbone-bf16", action="store_true",
        help="the Mask R-CNN backbone in bfloat16 (faster on CPUs with AMX or AVX512-BF16)",
    )  # fmt: skip
    parser.add_argument(
        "--accelerate", action=argparse.BooleanOptionalAction, default=True,
        help="the server uses the devices' priors (paper IV; default: on; --no-accelerate: the "
        "stock model on every frame)",
    )  # fmt: skip
    parser.add_argument(
        "--network", default="none", metavar="PROFILE",
        help=f"emulated link of every device: {', '.join(PROFILE_NAMES)} (default: %(default)s)",
    )  # fmt: skip
    parser.add_argument("--port", type=int, default=0, help="server port (default: 0, a free one)")
    parser.add_argument(
        "--quiet", action="store_true", help="no status lines from the server and devices"
    )
    parser.add_argument("--json", type=Path, help="write the per-client rows to this file")
    parser.add_argument(
        "--trace-dir", type=Path,
        help="write each device's per-frame trace here (device-N.jsonl, edgeis-client --trace)",
    )  # fmt: skip


def run_devices(
    endpoint: str,
    args: argparse.Namespace,
    workdir: Path,
    server: subprocess.Popen[bytes] | None = None,
) -> list[ClientReport]:
    """Run ``args.clients`` ``edgeis-client`` processes against ``endpoint`` (served by
    ``server``, watched while they run); their reports."""
    paths = [workdir / f"device-{n}.json" for n in range(args.clients)]
    if args.trace_dir is not None:
        args.trace_dir.mkdir(parents=True, exist_ok=True)
    commands = [
        device_command(
            n,
            endpoint,
            source=lasting(f"synthetic:{args.preset}:seed={n}", args.seconds),
            seconds=args.seconds,
            network=args.network,
            json_path=path,
            extra=["--preload", *trace_flags(args.trace_dir, n)],
            quiet=args.quiet,
        )
        for n, path in enumerate(paths)
    ]
    servers = [] if server is None else [server]
    return run_device_processes(commands, paths, run_s=args.seconds, servers=servers)


def format_table(reports: Sequence[ClientReport]) -> str:
    """One aligned row per client."""
    rows = [[title for title, _, _ in COLUMNS]]
    for report in reports:
        data = report.to_dict()
        rows.append(
            [
                "-"
                if isinstance(data[key], float) and math.isnan(data[key])
                else fmt.format(data[key])
                for _, key, fmt in COLUMNS
            ]
        )
    widths = [max(len(row[i]) for row in rows) for i in range(len(COLUMNS))]
    return "\n".join(
        "  ".join(c.rjust(w) for c, w in zip(row, widths, strict=True)) for row in rows
    )


def demo(args: argparse.Namespace) -> int:
    """Start the server, run the devices, stop the server, print and save the table."""
    if args.clients < 1 or args.seconds <= 0:
        raise ValueError("--clients must be >= 1 and --seconds > 0")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
    if args.port:
        require_free_port(args.port)
    endpoint = f"tcp/127.0.0.1:{args.port or free_port()}"
    server = start_server(
        endpoint,
        segmenter=args.segmenter,
        weights=args.weights,
        extra=[
            "--accelerate" if args.accelerate else "--no-accelerate",
            *(["--backbone-bf16"] if args.backbone_bf16 else []),
        ],
        quiet=args.quiet,
    )
    try:
        with tempfile.TemporaryDirectory(prefix="edgeis-demo-") as workdir:
            reports = run_devices(endpoint, args, Path(workdir), server)
    finally:
        server_rc = stop_process(server)
    print(format_table(reports))
    if args.json is not None:
        rows = [
            {
                k: (None if isinstance(v, float) and math.isnan(v) else v)
                for k, v in r.to_dict().items()
            }
            for r in reports
        ]
        config = {
            "clients": args.clients,
            "seconds": args.seconds,
            "preset": args.preset,
            "segmenter": args.segmenter,
            "network": args.network,
        }
        args.json.write_text(json.dumps({"clients": rows, "config": config}, indent=2) + "\n")
    if server_rc != 0:
        print(f"edgeis demo: the server exited with status {server_rc}", file=sys.stderr)
        return 1
    return 0
