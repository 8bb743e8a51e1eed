"""The real ``edgeis-server`` daemon as a child process, for fault and hostile-input tests.

``ServerProcess`` starts ``python -m edgeis.server.daemon`` with JSON log lines on stderr (kept
in a file), waits until it serves, and reads its resident memory from /proc; it can be killed
(SIGKILL, no clean shutdown) and started again on the same endpoint. ``HonestDevice`` is a
well-behaved client of it whose replies are checked against the scene's ground truth.
"""

from __future__ import annotations

import asyncio
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from edgeis.client.edge import EdgeStub
from edgeis.datasets import open_source
from edgeis.encoding.still import StillEncoder
from edgeis.masks import rings_to_mask
from edgeis.protocol import Hello, InferRequest
from edgeis.transport import AsyncZenoh
from tests.helpers import free_endpoint

READY_TIMEOUT_S = 60.0
# Bounds any OpenCV image decode in the daemon (read when cv2 loads): about 4x a 1080p frame.
OPENCV_PIXEL_LIMIT = str(4096 * 2160)


def rss_kib(pid: int) -> int:
    """Resident set size of process ``pid``, KiB."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise RuntimeError(f"no VmRSS for pid {pid}")


class ServerProcess:
    """One ``edgeis-server`` child: ``start``, ``wait_ready``, ``kill``, ``stop``, ``logs``."""

    def __init__(self, endpoint: str, log_path: Path, *extra_args: str, server_id: str = "edge-0"):
        self.endpoint = endpoint
        self.log_path = log_path
        self.server_id = server_id
        self.extra_args = extra_args
        self.process: subprocess.Popen[bytes] | None = None
        self._log_offset = 0
        self.ready_at = 0.0  # time.monotonic() when the last start was seen serving

    @property
    def pid(self) -> int:
        assert self.process is not None
        return self.process.pid

    def start(self) -> ServerProcess:
        env = dict(os.environ, OPENCV_IO_MAX_IMAGE_PIXELS=OPENCV_PIXEL_LIMIT)
        command = [
            sys.executable,
            "-m",
            "edgeis.server.daemon",
            "--server-id",
            self.server_id,
            "--listen",
            self.endpoint,
            "--log-json",
            "--segmenter",
            "oracle",
            *self.extra_args,
        ]
        self._log_offset = self.log_path.stat().st_size if self.log_path.exists() else 0
        with self.log_path.open("ab") as log:
            self.process = subprocess.Popen(command, stdout=log, stderr=log, env=env)
        return self

    def wait_ready(self, timeout_s: float = READY_TIMEOUT_S) -> float:
        """Block until the daemon logs that it serves; returns (and keeps) that monotonic time."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            assert self.process is not None
            if self.process.poll() is not None:
                raise RuntimeError(f"server exited with {self.process.returncode}: {self.text()}")
            if any("serving" in entry.get("msg", "") for entry in self.logs()):
                self.ready_at = time.monotonic()
                return self.ready_at
            time.sleep(0.02)
        raise TimeoutError(f"server not ready in {timeout_s} s: {self.text()}")

    def text(self) -> str:
        """Everything this start wrote to its log."""
        return self.log_path.read_bytes()[self._log_offset :].decode("utf-8", "replace")

    def logs(self) -> list[dict[str, Any]]:
        """The JSON log lines of this start (other lines skipped)."""
        entries = []
        for line in self.text().splitlines():
            try:
                entry = json.loads(line)
            except ValueError:
                continue
            if isinstance(entry, dict):
                entries.append(entry)
        return entries

    def rss_kib(self) -> int:
        return rss_kib(self.pid)

    def kill(self) -> None:
        """SIGKILL: no liveliness withdrawal, no replies, sockets reset by the kernel."""
        assert self.process is not None
        self.process.send_signal(signal.SIGKILL)
        self.process.wait(10)

    def stop(self, timeout_s: float = 15.0) -> int:
        """SIGTERM and wait (SIGKILL after ``timeout_s``); the exit status."""
        if self.process is None or self.process.poll() is not None:
            return self.process.returncode if self.process else 0
        self.process.terminate()
        try:
            return self.process.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.process.kill()
            return self.process.wait()


def configured_server(folder: Path, toml: str) -> ServerProcess:
    """A started, ready ``edgeis-server`` with ``toml`` as its config file (kept in ``folder``,
    beside its log)."""
    config = folder / "server.toml"
    config.write_text(toml)
    process = ServerProcess(free_endpoint(), folder / "server.log", "--config", str(config))
    process.start().wait_ready()
    return process


class HonestDevice:
    """A well-behaved client: Hello, then Infer on frames of ``source``, checked against truth."""

    def __init__(
        self, client: AsyncZenoh, client_id: str, source: str = "synthetic:easy:frames=30"
    ) -> None:
        self.source = open_source(source)
        self.client_id = client_id
        self.stub = EdgeStub(client, timeout_s=10)
        self.answered = 0

    async def hello(self) -> None:
        k = self.source.intrinsics
        await self.stub.hello(
            "edge-0",
            Hello(
                client_id=self.client_id, fx=k.fx, fy=k.fy, cx=k.cx, cy=k.cy, width=k.width,
                height=k.height, fps=self.source.fps,
            ),
        )  # fmt: skip

    async def infer_and_check(self, frame_id: int) -> None:
        frame = self.source.frame(frame_id)
        request = InferRequest(
            client_id=self.client_id,
            frame_id=frame_id,
            capture_time_s=time.time(),
            image=StillEncoder(codec="jpeg").encode(frame.image),
            source_ref=self.source.ref,
        )
        reply = (await self.stub.infer("edge-0", request)).reply
        truth = frame.truth
        assert truth is not None and reply.frame_id == frame_id
        height, width = frame.image.shape[:2]
        visible = [i for i in sorted(truth.classes) if truth.mask(i).sum() >= 64]
        assert len(reply.instances) >= len(visible) > 0
        for instance_id in visible:
            best = max(
                _iou(rings_to_mask(inst.rings, height, width), truth.mask(instance_id))
                for inst in reply.instances
                if inst.class_id == truth.classes[instance_id]
            )
            assert best > 0.9, (instance_id, best)
        self.answered += 1

    async def keep_asking(self, stop: asyncio.Event) -> None:
        frame_id = 0
        while not stop.is_set():
            await self.infer_and_check(frame_id % len(self.source))
            frame_id += 1
            await asyncio.sleep(0.05)


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum()) / max(1, int((a | b).sum()))
