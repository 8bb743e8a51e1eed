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
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from edgeis.client.report import ClientReport
from edgeis.datasets.synthetic.scene import PRESETS
from edgeis.netem.profiles import PROFILE_NAMES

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


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def require_free_port(port: int) -> None:
    """ValueError unless TCP ``port`` on 127.0.0.1 can be bound now (another server there would
    answer the demo's devices in its place)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        try:
            probe.bind(("127.0.0.1", port))
        except OSError as error:
            raise ValueError(
                f"port {port} is in use ({error.strerror}); is another server running there? "
                "Choose another --port, or 0 for a free one"
            ) from error


def start_server(
    endpoint: str,
    args: argparse.Namespace,
    *,
    server_id: str = "demo-edge",
    extra: Sequence[str] = (),
    quiet: bool = True,
) -> subprocess.Popen[bytes]:
    """Start ``edgeis-server`` called ``server_id`` listening on ``endpoint`` as a child
    process; ``extra`` are further ``edgeis-server`` flags (e.g. ``--mode client --connect``);
    ``quiet``: without its periodic status line."""
    command = [
        sys.executable,
        "-m",
        "edgeis.server.daemon",
        "--server-id",
        server_id,
        "--listen",
        endpoint,
        "--segmenter",
        args.segmenter,
        "--log-level",
        "warning",
        "--torch-threads",
        "1",  # the devices share this host: the model takes one core, not all of them
        "--allow-source",
        "synthetic:",  # the scenes the demo's, evaluation's and load test's devices play
        *(["--quiet"] if quiet else []),
        *extra,
    ]
    if args.weights is not None:
        command += ["--weights", str(args.weights)]
    return subprocess.Popen(command)


def stop_process(process: subprocess.Popen[bytes], timeout_s: float = 10.0) -> int:
    """SIGTERM a child process (a server, a device, the router) and wait for it; SIGKILL it if
    it does not stop in time."""
    process.terminate()
    try:
        return process.wait(timeout_s)
    except subprocess.TimeoutExpired:
        process.kill()
        return process.wait()


def device_command(
    number: int,
    endpoint: str,
    *,
    source: str,
    seconds: float,
    network: str,
    json_path: Path,
    extra: Sequence[str] = (),
    network_seed: int | None = None,
    quiet: bool = True,
) -> list[str]:
    """The ``edgeis-client`` command line of device ``number`` (client id ``device-<number>``,
    link seed ``network_seed``, by default ``number``) connecting to ``endpoint`` and writing
    its report to ``json_path``; ``quiet``: without its periodic status line."""
    return [
        sys.executable,
        "-m",
        "edgeis.client.app",
        "--client-id",
        f"device-{number}",
        "--source",
        source,
        "--connect",
        endpoint,
        "--seconds",
        str(seconds),
        "--server-wait",
        "60",
        "--network",
        network,
        "--network-seed",
        str(number if network_seed is None else network_seed),
        "--json",
        str(json_path),
        *(["--quiet"] if quiet else []),
        *extra,
    ]


# Beyond its run time a device may take this long: its wait for a server (``--server-wait``,
# 60 s), its start-up and its preload.
DEVICE_GRACE_S = 120.0


def run_device_processes(
    commands: Sequence[Sequence[str]],
    paths: Sequence[Path],
    *,
    run_s: float,
    servers: Sequence[subprocess.Popen[bytes]] = (),
) -> list[ClientReport]:
    """Start one device process per command and wait for all of them, at most ``run_s`` +
    DEVICE_GRACE_S; their reports, read from ``paths``. ChildProcessError if any failed or
    overran, or if one of ``servers`` exited while they ran (the devices would wait for it, then
    run without it). Any device still running on the way out (a failure, a time-out, Ctrl-C) is
    stopped."""
    devices: list[subprocess.Popen[bytes]] = []
    limit_s = run_s + DEVICE_GRACE_S
    deadline = time.monotonic() + limit_s
    try:
        for command in commands:
            # each writes its report to its JSON file: its own table on stdout is not wanted
            devices.append(subprocess.Popen(command, stdout=subprocess.DEVNULL))
        failed = []
        running = dict(enumerate(devices))
        while running:
            for n, device in list(running.items()):
                code = device.poll()
                if code is not None:
                    del running[n]
                    if code != 0:
                        failed.append(f"device {n} (exit {code})")
            for server in servers:
                if server.poll() is not None:
                    raise ChildProcessError(
                        f"the server exited (status {server.returncode}) while the devices ran"
                    )
            if running and time.monotonic() > deadline:
                first = min(running)
                raise ChildProcessError(
                    f"device {first} still running {limit_s:.0f} s after its start"
                )
            time.sleep(0.05)
        if failed:
            raise ChildProcessError(f"devices failed: {', '.join(failed)}")
    finally:
        for device in devices:
            if device.poll() is None:
                stop_process(device)
    return [read_report(path) for path in paths]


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
            source=f"synthetic:{args.preset}:seed={n}",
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


def trace_flags(trace_dir: Path | None, number: int) -> list[str]:
    """``edgeis-client`` flags writing device ``number``'s trace into ``trace_dir`` (none)."""
    return [] if trace_dir is None else ["--trace", str(trace_dir / f"device-{number}.jsonl")]


def read_report(path: Path) -> ClientReport:
    """A ClientReport from an ``edgeis-client --json`` file (null read back as NaN)."""
    data = json.loads(path.read_text())
    return ClientReport(**{k: (math.nan if v is None else v) for k, v in data.items()})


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
        endpoint, args, extra=["--backbone-bf16"] if args.backbone_bf16 else [], quiet=args.quiet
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
