"""Small helpers shared by the tests (imported as ``tests.helpers``)."""

from __future__ import annotations

import contextlib
import signal
import socket
import subprocess
from collections.abc import Iterator

import numpy as np

from edgeis.server.segmenters import Detection


def free_endpoint() -> str:
    """A ``tcp/127.0.0.1:PORT`` endpoint on a port that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{probe.getsockname()[1]}"


class CornerSquareSegmenter:
    """A model stand-in: one 'box' (class 1, score 0.9) at rows/cols 4..19 of every frame."""

    name = "square"
    class_names = ("background", "box")
    input_sides = (0, 0)

    def segment(self, tasks):
        out = []
        for task in tasks:
            mask = np.zeros(task.image.shape[:2], bool)
            mask[4:20, 4:20] = True
            out.append([Detection(class_id=1, score=0.9, mask=mask)])
        return out


async def greet(zenoh, server_id: str, *client_ids: str) -> None:
    """Say Hello to ``server_id`` as each of ``client_ids`` (a server serves Infer only after)."""
    from edgeis.client.edge import EdgeStub
    from edgeis.protocol import Hello

    stub = EdgeStub(zenoh, timeout_s=5.0)
    for client_id in client_ids:
        hello = Hello(client_id=client_id, fx=1, fy=1, cx=0, cy=0, width=32, height=24, fps=30)
        await stub.hello(server_id, hello)


@contextlib.contextmanager
def reaped(command: list[str], **popen: object) -> Iterator[subprocess.Popen[str]]:
    """``command`` started with its output piped as text, and killed on the way out if it is
    still running (a failed test must not leave a server serving)."""
    with _sigint_as_in_a_terminal():
        process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                   text=True, **popen)  # type: ignore[call-overload]  # fmt: skip
    try:
        yield process
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()


@contextlib.contextmanager
def _sigint_as_in_a_terminal() -> Iterator[None]:
    """Children started inside get SIGINT at its default, as a terminal's Ctrl-C finds it. A
    suite started in the background by a shell without job control ignores SIGINT, and an
    ignored signal stays ignored across exec (Python then installs no KeyboardInterrupt), while
    a caught one is reset to the default: so catch it for the moment of the start."""
    ignored = signal.getsignal(signal.SIGINT) == signal.SIG_IGN
    if ignored:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        if ignored:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
