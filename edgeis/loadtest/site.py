"""The load test's site: its configuration, and the zenoh router and edge servers it starts
(each its own process), shared by the live load test and the replay."""

from __future__ import annotations

import contextlib
import select
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from edgeis.netem.mix import MixEntry
from edgeis.processes import free_port, start_server, stop_process

SERVER_START_TIMEOUT_S = 90.0


@dataclass(frozen=True, kw_only=True)
class LoadTestConfig:
    """One load test.

    stages: device counts, run one after another (``--ramp``; else ``(clients,)``).
    seconds: run time of each stage, s. servers: edge servers on the site. preset: synthetic
    scene preset (device n plays seed n). segmenter / weights / oracle_latency_ms /
    oracle_per_image_ms: what the servers run (the oracle's modelled model time, ms per batch
    and per frame). server_device: the torch device the servers' Mask R-CNN runs on (``cpu``,
    ``cuda``, ``cuda:1``; ``edgeis-server --device``). client_flags: further ``edgeis-client``
    flags for every device.
    warmup_seconds: an unreported first stage of max(stages) devices, so that the servers'
    one-off costs (imports, opening each device's scene) fall outside the measured stages.
    """

    stages: tuple[int, ...]
    mix: tuple[MixEntry, ...]
    seconds: float
    servers: int = 1
    preset: str = "medium"
    segmenter: str = "oracle"
    weights: Path | None = None
    oracle_latency_ms: float = 0.0
    oracle_per_image_ms: float = 0.0
    server_device: str = "cpu"
    client_flags: tuple[str, ...] = ()
    warmup_seconds: float = 5.0

    def __post_init__(self) -> None:
        if not self.stages or min(self.stages) < 1:
            raise ValueError(f"every stage needs >= 1 client, got {self.stages}")
        if self.seconds <= 0 or self.servers < 1:
            raise ValueError("--seconds must be > 0 and --servers >= 1")


ROUTER_START_S = 30.0  # the router prints "router ready" within this, or the test stops


def server_ids(count: int) -> list[str]:
    """``edge-0`` .. ``edge-<count-1>``."""
    return [f"edge-{n}" for n in range(count)]


def server_flags(config: LoadTestConfig, router_endpoint: str) -> list[str]:
    """The ``edgeis-server`` flags of every server on the site: client mode on the router, no
    rate limit, the oracle's modelled time and the Mask R-CNN's device."""
    return [
        "--mode", "client", "--connect", router_endpoint, "--rate-limit", "0",
        "--oracle-latency-ms", str(config.oracle_latency_ms),
        "--oracle-per-image-ms", str(config.oracle_per_image_ms),
        *(["--device", config.server_device] if config.segmenter == "maskrcnn" else []),
    ]  # fmt: skip


@contextlib.contextmanager
def site(config: LoadTestConfig) -> Iterator[str]:
    """Start the router and the servers; yield the router's endpoint; stop them all."""
    router_endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = subprocess.Popen(
        [sys.executable, "-m", "edgeis.loadtest.router", "--listen", router_endpoint],
        stdout=subprocess.PIPE,
    )
    servers: list[subprocess.Popen[bytes]] = []
    extra = server_flags(config, router_endpoint)
    try:
        assert router.stdout is not None
        ready, _, _ = select.select([router.stdout], [], [], ROUTER_START_S)
        if not ready or router.stdout.readline().strip() != b"router ready":
            # servers in client mode need it up to start
            raise ChildProcessError(f"the zenoh router did not start in {ROUTER_START_S:.0f} s")
        for server_id in server_ids(config.servers):
            endpoint = f"tcp/127.0.0.1:{free_port()}"
            servers.append(
                start_server(
                    endpoint,
                    segmenter=config.segmenter,
                    weights=config.weights,
                    server_id=server_id,
                    extra=extra,
                )
            )
        yield router_endpoint
    finally:
        for server in servers:
            stop_process(server)
        stop_process(router)
        router.stdout.close()
