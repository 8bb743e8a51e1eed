"""Process-level helpers shared by the entry points: the event loop and logging."""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import re
import signal
from collections.abc import Coroutine
from typing import Any, NoReturn, TypeVar

T = TypeVar("T")

LOG_LEVELS = ("debug", "info", "warning", "error")
_ZENOH_SOURCE = re.compile(r" at \S+\.rs:\d+\.?")


def run(main: Coroutine[Any, Any, T]) -> T:
    """Run ``main`` on uvloop when it is installed, else on asyncio's default loop."""
    try:
        import uvloop
    except ImportError:
        return asyncio.run(main)
    return uvloop.run(main)


def stop_on_signals(stop: asyncio.Event) -> None:
    """Set ``stop`` on SIGINT or SIGTERM (call from the running loop)."""
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)


class CommandParser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line (the program, the error, where the
    help is) instead of the whole usage text before the error; exit status 2 as argparse's."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: {message} (see {self.prog} --help)\n")


def positive_float(text: str) -> float:
    """An argparse type: a finite number > 0."""
    value = float(text)
    if not 0 < value < float("inf"):
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text}")
    return value


def add_watch_arguments(
    parser: argparse.ArgumentParser, *, log_level: str, status_period_s: float
) -> None:
    """The flags of what a running process shows: --status-every, --quiet, --log-level."""
    parser.add_argument(
        "--status-every", type=positive_float, default=status_period_s, metavar="S",
        help="seconds between status lines (default: %(default)s)",
    )  # fmt: skip
    parser.add_argument("--quiet", action="store_true", help="no status lines while it runs")
    parser.add_argument(
        "--log-level", default=log_level, choices=LOG_LEVELS, help="default: %(default)s"
    )


def show_status(quiet: bool) -> None:
    """Let the ``edgeis.status`` logger's INFO lines through at any --log-level, unless
    ``quiet``."""
    if not quiet:
        logging.getLogger("edgeis.status").setLevel(logging.INFO)


def zenoh_message(error: BaseException) -> str:
    """A zenoh error's text without the Rust source locations it carries ("... at
    /root/.cargo/.../unicast.rs:338."), for a one-line message."""
    return _ZENOH_SOURCE.sub("", str(error)).strip().rstrip(".") or type(error).__name__


class _JsonFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        entry = {
            "t": round(record.created, 3),
            "level": record.levelname.lower(),
            "logger": record.name,
            "msg": record.getMessage(),
        }
        entry.update(getattr(record, "fields", {}))
        if record.exc_info:
            entry["exc"] = self.formatException(record.exc_info)
        return json.dumps(entry)


def setup_logging(level: str = "info", *, json_lines: bool = False) -> None:
    """Log to stderr at ``level``; ``json_lines`` gives one JSON object per line."""
    handler = logging.StreamHandler()
    if json_lines:
        handler.setFormatter(_JsonFormatter())
    else:
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    logging.basicConfig(level=level.upper(), handlers=[handler], force=True)
