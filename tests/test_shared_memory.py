"""Shared memory and the server: off unless configured, and the size limit holds on that path.

Each device is its own process whose zenoh session sends its request from a 16 MiB shared-memory
pool (zenoh-python's ``ShmProvider``), as a device on the server's host may. A server session that
accepts shared memory maps each such device's segment and keeps it mapped after the device has
gone; the default server's session accepts none, so the payload comes over TCP.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from edgeis.protocol import StatusCode, decode_reply
from tests.daemon_harness import configured_server, rss_kib

KEY = "edgeis/v2/srv/edge-0/cam-1/edgeis.Segmentation/Infer"
SESSIONS = 60
GROWTH_LIMIT_BYTES = 32 * 1024 * 1024

# A device session with a shared-memory pool: one request whose payload lives in the pool.
# Prints the reply's bytes as hex, or "error".
DEVICE = r"""
import json, sys, time
import zenoh
from zenoh import shm
endpoint, key, size = sys.argv[1], sys.argv[2], int(sys.argv[3])
config = zenoh.Config()
config.insert_json5("mode", '"peer"')
config.insert_json5("connect/endpoints", json.dumps([endpoint]))
config.insert_json5("listen/endpoints", "[]")
config.insert_json5("scouting/multicast/enabled", "false")
with zenoh.open(config) as session:
    time.sleep(0.3)
    provider = shm.ShmProvider.default_backend(16 << 20)
    buffer = provider.alloc(size)
    buffer[0:size] = b"\x00" * size
    replies = list(session.get(key, payload=zenoh.ZBytes(buffer), timeout=5.0))
    ok = [r.ok.payload.to_bytes() for r in replies if r.ok is not None]
    print(ok[0].hex() if ok else "error")
"""


def shm_mappings(pid: int) -> int:
    """Bytes of /dev/shm files mapped into process ``pid``."""
    total = 0
    for line in Path(f"/proc/{pid}/maps").read_text().splitlines():
        if "/dev/shm/" in line:
            start, end = line.split()[0].split("-")
            total += int(end, 16) - int(start, 16)
    return total


def dev_shm_used() -> int:
    """Bytes in use on /dev/shm (all processes)."""
    stat = os.statvfs("/dev/shm")
    return (stat.f_blocks - stat.f_bfree) * stat.f_frsize


def device(endpoint: str, size: int) -> bytes | None:
    """One device process's request of ``size`` bytes from shared memory; its reply's bytes."""
    done = subprocess.run(
        [sys.executable, "-c", DEVICE, endpoint, KEY, str(size)],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    answer = done.stdout.strip().splitlines()[-1]
    return None if answer == "error" else bytes.fromhex(answer)


@pytest.mark.slow
def test_sixty_shared_memory_sessions_leave_the_servers_memory_and_dev_shm_as_they_were(
    tmp_path,
):
    process = configured_server(tmp_path, "")
    try:
        rss_before, shm_before = rss_kib(process.pid) * 1024, dev_shm_used()
        started = time.monotonic()
        statuses = set()
        for _ in range(SESSIONS):
            reply = device(process.endpoint, 200_000)
            assert reply is not None
            statuses.add(decode_reply(reply).status)
        time.sleep(1.0)
        rss_after, shm_after = rss_kib(process.pid) * 1024, dev_shm_used()
        mapped = shm_mappings(process.pid)
    finally:
        assert process.stop() == 0, process.text()[-2000:]
    print(
        f"\n{SESSIONS} shared-memory device sessions in {time.monotonic() - started:.0f} s: "
        f"server RSS {rss_before / 2**20:.1f} -> {rss_after / 2**20:.1f} MiB, /dev/shm "
        f"{shm_before / 2**20:.1f} -> {shm_after / 2**20:.1f} MiB, mapped in the server "
        f"{mapped / 2**20:.1f} MiB"
    )
    assert statuses == {StatusCode.INVALID_ARGUMENT}  # each was read and answered (not Infer)
    assert rss_after - rss_before < GROWTH_LIMIT_BYTES
    assert shm_after - shm_before < GROWTH_LIMIT_BYTES
    assert mapped == 0


def test_with_shared_memory_configured_the_size_limit_still_holds(tmp_path):
    limit = 1024 * 1024
    process = configured_server(
        tmp_path, f"max_request_bytes = {limit}\n[zenoh]\nshared_memory = true\n"
    )
    try:
        small = device(process.endpoint, 200_000)
        big = device(process.endpoint, 3 * limit)  # over zenoh's limit too, but in shared memory
        mapped = shm_mappings(process.pid)
    finally:
        assert process.stop() == 0, process.text()[-2000:]
    assert small is not None and decode_reply(small).status == StatusCode.INVALID_ARGUMENT
    assert mapped > 0  # the control: configured on, the device's segment is mapped
    assert big is not None
    refused = decode_reply(big)
    assert refused.status == StatusCode.RESOURCE_EXHAUSTED
    assert refused.detail == "request: is over the size limit"
