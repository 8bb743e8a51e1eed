"""Child processes of a local deployment: the ``edgeis-server`` daemon and ``edgeis-client``
devices started, watched and stopped, and free loopback ports for them.

Shared by ``edgeis demo``, the live mode of ``edgeis eval`` and ``edgeis loadtest``; every
party is its own process, as in a deployment.
"""

from __future__ import annotations

import json
import math
import socket
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from edgeis.client.report import ClientReport


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def require_free_port(port: int) -> None:
    """ValueError unless TCP ``port`` on 127.0.0.1 can be bound now (another server there would
    answer the devices in its place)."""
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
    *,
    segmenter: str = "maskrcnn",
    weights: Path | None = None,
    server_id: str = "demo-edge",
    extra: Sequence[str] = (),
    quiet: bool = True,
) -> subprocess.Popen[bytes]:
    """Start ``edgeis-server`` called ``server_id`` listening on ``endpoint`` as a child
    process, serving ``segmenter`` (``maskrcnn`` with ``weights``, default the bundled model, or
    ``oracle``); ``extra`` are further ``edgeis-server`` flags (e.g. ``--mode client --connect``);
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
        segmenter,
        "--log-level",
        "warning",
        "--torch-threads",
        "1",  # the devices share this host: the model takes one core, not all of them
        "--allow-source",
        "synthetic:",  # the scenes the demo's, evaluation's and load test's devices play
        *(["--quiet"] if quiet else []),
        *extra,
    ]
    if weights is not None:
        command += ["--weights", str(weights)]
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


def trace_flags(trace_dir: Path | None, number: int) -> list[str]:
    """``edgeis-client`` flags writing device ``number``'s trace into ``trace_dir`` (none)."""
    return [] if trace_dir is None else ["--trace", str(trace_dir / f"device-{number}.jsonl")]


def read_report(path: Path) -> ClientReport:
    """A ClientReport from an ``edgeis-client --json`` file (null read back as NaN)."""
    data = json.loads(path.read_text())
    return ClientReport(**{k: (math.nan if v is None else v) for k, v in data.items()})
