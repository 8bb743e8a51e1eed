"""``edgeis loadtest``: the field deployment live — N devices, one or more edge servers.

    edgeis loadtest --clients 8 --mix wifi-5ghz:5,lte:3 --seconds 30 --json load.json
                    [--servers 2] [--ramp 8,16,32] [--oracle-latency-ms 60]

Every party is its own process, as on site: a zenoh router (``edgeis.loadtest.router``), the
edge servers (``edgeis-server``, zenoh client mode, connected to the router) and one
``edgeis-client`` per device, each behind its own netem link (the mix) to the router, choosing
its server by liveliness and published load. A watcher session subscribes to the servers'
Stats for the whole run. With ``--ramp`` the same router and servers take stage after stage of
devices; each stage reports per device fps, mask age, IoU and errors, per server queue depth,
batch sizes and drops, and whether the targets held (``edgeis.loadtest.report``).

What it shows depends on the host: every device runs its tracker in real time, about one core
per device at camera rate, so on a machine with fewer cores than devices the devices, not the
edge, are what saturates (frames dropped, masks old). To load real servers at the full request
rate of many devices on a small machine, replay recorded streams instead (``--replay``,
``edgeis.loadtest.replay``); to study accuracy under sharing, simulate the field on a virtual
clock (``edgeis field``).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from edgeis.datasets.synthetic.source import lasting
from edgeis.loadtest.report import (
    DEVICE_COLUMNS,
    SERVER_COLUMNS,
    StageResult,
    device_row,
    format_table,
)
from edgeis.loadtest.site import SERVER_START_TIMEOUT_S, LoadTestConfig, server_ids, site
from edgeis.loadtest.watch import StatsWatcher
from edgeis.netem.mix import assign_networks, parse_mix
from edgeis.processes import (
    device_command,
    run_device_processes,
)


def add_loadtest_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--clients", type=int, default=8, help="devices (one stage)")
    parser.add_argument(
        "--ramp", help="comma-separated device counts run one after another, e.g. 8,16,32"
    )
    parser.add_argument(
        "--mix", default="wifi-5ghz:5,lte:3", help="netem profiles and counts, scaled to N"
    )
    parser.add_argument("--seconds", type=float, default=30.0, help="run time per stage (s)")
    parser.add_argument("--servers", type=int, default=1, help="edge servers on the site")
    parser.add_argument("--preset", default="medium", help="synthetic scene preset")
    parser.add_argument("--segmenter", choices=("oracle", "maskrcnn"), default="oracle")
    parser.add_argument("--weights", type=Path, help="Mask R-CNN checkpoint (maskrcnn)")
    parser.add_argument(
        "--server-device", default="cpu",
        help="torch device of the servers' Mask R-CNN (maskrcnn): cpu, cuda, cuda:1",
    )  # fmt: skip
    parser.add_argument("--oracle-latency-ms", type=float, default=0.0)
    parser.add_argument("--oracle-per-image-ms", type=float, default=0.0)
    parser.add_argument("--tracker", help="device tracker (edgeis-client --tracker)")
    parser.add_argument("--policy", help="offload policy (edgeis-client --policy)")
    parser.add_argument("--fps", type=float, help="device capture rate (default: the source's)")
    parser.add_argument(
        "--preload", action="store_true",
        help="devices read their frames into memory first (edgeis-client --preload; about "
        "1.2 MB a frame per device)",
    )  # fmt: skip
    parser.add_argument(
        "--warmup", type=float, default=5.0, help="unreported warm-up stage (s, 0 = none)"
    )
    parser.add_argument(
        "--replay", type=Path,
        help="replay recorded request streams (a folder of *.edgeis-requests, or one file) "
        "instead of running devices: thin replayers, many per process (edgeis.loadtest.replay)",
    )  # fmt: skip
    parser.add_argument(
        "--rate-scale", type=float, default=1.0,
        help="--replay: send at the recorded times divided by this (2 = twice the rate)",
    )  # fmt: skip
    parser.add_argument(
        "--timeout", type=float, default=2.0, dest="request_timeout_s",
        help="--replay: each request's timeout, s",
    )  # fmt: skip
    parser.add_argument("--json", type=Path, help="write every stage's results here")


def config_from_args(args: argparse.Namespace) -> LoadTestConfig:
    stages = tuple(int(n) for n in args.ramp.split(",")) if args.ramp else (int(args.clients),)
    flags: list[str] = []
    for name in ("tracker", "policy", "fps"):
        if getattr(args, name):
            flags += [f"--{name}", str(getattr(args, name))]
    if args.preload:
        flags.append("--preload")
    return LoadTestConfig(
        stages=stages,
        mix=parse_mix(args.mix),
        seconds=args.seconds,
        servers=args.servers,
        preset=args.preset,
        segmenter=args.segmenter,
        weights=args.weights,
        oracle_latency_ms=args.oracle_latency_ms,
        oracle_per_image_ms=args.oracle_per_image_ms,
        server_device=args.server_device,
        client_flags=tuple(flags),
        warmup_seconds=args.warmup,
    )


async def run_stage(
    config: LoadTestConfig,
    clients: int,
    router: str,
    watcher: StatsWatcher,
    workdir: Path,
    *,
    seconds: float | None = None,
) -> StageResult:
    """Run ``clients`` devices for ``seconds`` (default ``config.seconds``); the stage."""
    seconds = config.seconds if seconds is None else seconds
    networks = assign_networks(config.mix, clients)
    paths = [workdir / f"stage-{clients}-device-{n}.json" for n in range(clients)]
    started = time.time()
    commands = [
        device_command(
            n,
            router,
            source=lasting(f"synthetic:{config.preset}:seed={n}", seconds),
            seconds=seconds,
            network=networks[n],
            json_path=paths[n],
            extra=config.client_flags,
        )
        for n in range(clients)
    ]
    reports = await asyncio.to_thread(run_device_processes, commands, paths, run_s=seconds)
    await asyncio.sleep(1.5)  # one more Stats period, so the stage's last requests are counted
    servers = tuple(watcher.log.summarise(since_s=started))
    model_ms = {s.server_id: s.model_ms_p50 for s in servers}
    rows = tuple(
        device_row(r, networks[n], model_ms.get(r.server_id, 0.0)) for n, r in enumerate(reports)
    )
    return StageResult(
        clients=clients,
        seconds=seconds,
        devices=rows,
        servers=servers,
        load_average=os.getloadavg()[0],
    )


async def run_loadtest(config: LoadTestConfig, workdir: Path) -> list[StageResult]:
    """Start the site, run every stage in turn, stop the site."""
    results = []
    with site(config) as router:
        async with StatsWatcher(router) as watcher:
            await watcher.wait_for(set(server_ids(config.servers)), SERVER_START_TIMEOUT_S)
            if config.warmup_seconds > 0:
                warm = max(config.stages)
                await run_stage(
                    config, warm, router, watcher, workdir, seconds=config.warmup_seconds
                )
            for clients in config.stages:
                result = await run_stage(config, clients, router, watcher, workdir)
                print(stage_text(result), flush=True)
                results.append(result)
    return results


def stage_text(result: StageResult) -> str:
    """A stage as text: the device table, the server table, the verdict."""
    verdict = "SATURATED (a target missed)" if result.saturated else "all targets met"
    return "\n".join(
        [
            f"== {result.clients} devices, {result.seconds:g} s, load average "
            f"{result.load_average:.1f}: {verdict}",
            format_table(result.devices, DEVICE_COLUMNS),
            format_table(result.servers, SERVER_COLUMNS),
        ]
    )


def saturation_point(results: Sequence[StageResult]) -> int | None:
    """Devices of the first stage that missed a target, or None when none did."""
    return next((r.clients for r in results if r.saturated), None)


def loadtest(args: argparse.Namespace) -> int:
    """``edgeis loadtest``: run the stages, print them, save them as JSON."""
    if args.replay is not None:
        from edgeis.loadtest.replay_command import replay_command

        return replay_command(args, config_from_args(args))
    config = config_from_args(args)
    if args.json is not None:  # its folder too: the stages are not lost to a missing one
        args.json.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="edgeis-loadtest-") as workdir:
        results = asyncio.run(run_loadtest(config, Path(workdir)))
    point = saturation_point(results)
    print(f"saturates at: {point} devices" if point else "no stage saturated")
    if args.json is not None:
        document = {
            "stages": [r.to_dict() for r in results],
            "saturates_at_clients": point,
            "config": {
                "stages": list(config.stages),
                "mix": {e.network: e.count for e in config.mix},
                "seconds": config.seconds,
                "servers": config.servers,
                "preset": config.preset,
                "segmenter": config.segmenter,
                "oracle_latency_ms": config.oracle_latency_ms,
                "oracle_per_image_ms": config.oracle_per_image_ms,
                "server_device": config.server_device,
                "client_flags": list(config.client_flags),
                "host_cpus": os.cpu_count(),
            },
        }
        args.json.write_text(json.dumps(document, indent=2) + "\n")
    return 0
