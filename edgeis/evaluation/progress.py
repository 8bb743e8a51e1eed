"""A text progress bar for long evaluations, on stderr, without dependencies.

On a terminal the bar is redrawn in place (``\\r``): ``[#####.....] 12/25  fig10 eaar lte  1m02s
elapsed, ~1m10s left``. Anywhere else (a log file, a pipe, CI) it prints one line per finished
step instead, so logs stay readable.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TextIO


def format_duration(seconds: float) -> str:
    """``"42s"``, ``"3m05s"`` or ``"1h02m"``."""
    seconds = max(0, round(seconds))
    if seconds < 60:
        return f"{seconds}s"
    if seconds < 3600:
        return f"{seconds // 60}m{seconds % 60:02d}s"
    return f"{seconds // 3600}h{seconds % 3600 // 60:02d}m"


class Progress:
    """Progress over ``total`` steps. ``start(label)`` before a step, ``done()`` after it.

    interactive: redraw one bar in place (default: whether ``stream`` is a terminal).
    """

    def __init__(
        self,
        total: int,
        *,
        stream: TextIO | None = None,
        interactive: bool | None = None,
        width: int = 30,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if total < 0:
            raise ValueError(f"total must be >= 0, got {total}")
        self.total = total
        self.finished = 0
        self._stream = stream if stream is not None else sys.stderr
        self._interactive = self._stream.isatty() if interactive is None else interactive
        self._width = width
        self._clock = clock
        self._t0 = clock()
        self._step_t0 = self._t0
        self._label = ""

    def start(self, label: str) -> None:
        """Step ``finished + 1`` (described by ``label``) begins."""
        self._label = label
        self._step_t0 = self._clock()
        if self._interactive:
            self._draw()

    def done(self, note: str = "") -> None:
        """The current step finished; ``note`` (e.g. its result) goes on its log line."""
        self.finished += 1
        now = self._clock()
        if self._interactive:
            self._draw()
            if self.finished >= self.total:
                self._stream.write("\n")
        else:
            extra = f"  {note}" if note else ""
            self._stream.write(
                f"[{self.finished}/{self.total}] {self._label} "
                f"({format_duration(now - self._step_t0)}){extra}\n"
            )
        self._stream.flush()

    def line(self) -> str:
        """The bar as it would be drawn now."""
        share = self.finished / self.total if self.total else 1.0
        filled = round(share * self._width)
        elapsed = self._clock() - self._t0
        text = (
            f"[{'#' * filled}{'.' * (self._width - filled)}] {self.finished}/{self.total}  "
            f"{self._label}  {format_duration(elapsed)} elapsed"
        )
        if 0 < self.finished < self.total:
            left = elapsed / self.finished * (self.total - self.finished)
            text += f", ~{format_duration(left)} left"
        return text

    def _draw(self) -> None:
        self._stream.write("\r\x1b[2K" + self.line())
        self._stream.flush()
