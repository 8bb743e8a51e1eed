"""``edgeis loadtest --replay PATH``: the stages of a replay against a live site.

    edgeis loadtest --replay streams/ [--clients 8 | --ramp 1,2,4,8,16] [--rate-scale 1]
                    [--mix wifi-5ghz:5,lte:3] [--seconds 20] [--servers 1] --json replay.json

The site (a zenoh router and ``--servers`` real ``edgeis-server`` processes) is the live load
test's (``edgeis.loadtest.site``); the devices are ``edgeis.loadtest.replay``'s thin
replayers. The JSON: ``{"stages": [{"clients", "requests", "status_counts", "latency_ms_p50",
"latency_ms_p95", "latency_ms_p99", "offered_per_s", "answered_per_s", "fairness_answered",
"devices", "servers"}], "knee", "config"}``.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import sys
import time
from pathlib import Path

from edgeis.client.recording import STREAM_SUFFIX, RequestStream, StreamError, read_stream
from edgeis.loadtest.replay import ReplayStage, replay_knee, run_replay_stage, warm_up
from edgeis.loadtest.site import (
    SERVER_START_TIMEOUT_S,
    LoadTestConfig,
    server_ids,
    site,
)
from edgeis.loadtest.watch import StatsWatcher
from edgeis.netem.mix import assign_networks


def load_streams(path: Path) -> list[RequestStream]:
    """The streams in ``path``: one file, or every ``*.edgeis-requests`` in a folder (sorted);
    ValueError when there are none or one cannot be read."""
    files = sorted(path.glob(f"*{STREAM_SUFFIX}")) if path.is_dir() else [path]
    if not files or not files[0].exists():
        raise ValueError(f"--replay {path}: no request stream (*{STREAM_SUFFIX}) there")
    streams = [read_stream(f) for f in files]
    empty = [s.path.name for s in streams if not s.requests]
    if empty:
        raise ValueError(f"--replay {path}: streams without requests: {', '.join(empty)}")
    return streams


async def run_replay(
    config: LoadTestConfig, streams: list[RequestStream], *, rate_scale: float,
    request_timeout_s: float,
) -> list[ReplayStage]:  # fmt: skip
    """Start the site, have it open every stream's source, replay each stage in turn, stop
    it."""
    longest = max(s.duration_s for s in streams) / rate_scale
    seconds = min(config.seconds, longest)
    stages = []
    with site(config) as router:
        async with StatsWatcher(router) as watcher:
            await watcher.wait_for(set(server_ids(config.servers)), SERVER_START_TIMEOUT_S)
            await warm_up(streams, router)  # the servers open every stream's source first
            for clients in config.stages:
                started = time.time()  # the watcher keeps wall-clock arrival times
                outcomes = await run_replay_stage(
                    streams=streams, clients=clients,
                    networks=assign_networks(config.mix, clients), router=router,
                    rate_scale=rate_scale, seconds=seconds, request_timeout_s=request_timeout_s,
                )  # fmt: skip
                await asyncio.sleep(1.5)  # one more Stats period
                servers = tuple(s.to_dict() for s in watcher.log.summarise(since_s=started))
                stage = ReplayStage(
                    clients=clients, seconds=seconds, outcomes=outcomes, servers=servers
                )
                row = stage.to_dict()
                print(f"== {clients} replaying devices, {seconds:g} s: {row['requests']} "
                      f"requests, {row['status_counts']}, latency p50 {row['latency_ms_p50']} "
                      f"p99 {row['latency_ms_p99']} ms", flush=True)  # fmt: skip
                stages.append(stage)
    return stages


def replay_command(args: argparse.Namespace, config: LoadTestConfig) -> int:
    """``edgeis loadtest --replay``: run, print, write the JSON."""
    try:
        if not args.rate_scale > 0 or not args.request_timeout_s > 0:
            raise ValueError("--rate-scale and --timeout must be > 0")
        streams = load_streams(args.replay)
    except (StreamError, ValueError) as error:
        print(f"edgeis loadtest: {error}", file=sys.stderr)
        return 2
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
    stages = asyncio.run(run_replay(
        config, streams, rate_scale=args.rate_scale, request_timeout_s=args.request_timeout_s
    ))  # fmt: skip
    rows = [s.to_dict() for s in stages]
    knee = replay_knee(rows)
    print(f"knee: {knee}" if knee else "no knee: p95 latency never doubled")
    if args.json is not None:
        document = {
            "stages": rows, "knee": knee,
            "config": {
                "streams": [str(s.path) for s in streams], "rate_scale": args.rate_scale,
                "stages": list(config.stages), "mix": {e.network: e.count for e in config.mix},
                "servers": config.servers, "segmenter": config.segmenter,
                "oracle_latency_ms": config.oracle_latency_ms,
                "oracle_per_image_ms": config.oracle_per_image_ms,
                "request_timeout_s": args.request_timeout_s, "host_cpus": os.cpu_count(),
            },
        }  # fmt: skip
        args.json.write_text(json.dumps(document, indent=2) + "\n")
    return 0
