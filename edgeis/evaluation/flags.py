"""Values of the evaluation commands' flags that name three numbers, parsed in one place:
``--device-ms PROCESS,PREPARE,ACCEPT`` and ``--tile-qualities H,M,L`` (``edgeis eval``,
``edgeis field``). Each mistake is a ValueError naming the flag, for a one-line error."""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

from edgeis.evaluation.field.device import DeviceTiming

N = TypeVar("N", int, float)


def three_values(flag: str, text: str, cast: Callable[[str], N], expected: str) -> tuple[N, N, N]:
    """``text`` as three comma-separated values of ``cast``; ValueError naming ``flag`` and
    what it ``expected`` otherwise."""
    try:
        first, second, third = (cast(x) for x in text.split(","))
    except ValueError:
        raise ValueError(f"{flag} {text!r}: expected three {expected}") from None
    return first, second, third


def device_timing(text: str | None) -> DeviceTiming:
    """``--device-ms PROCESS,PREPARE,ACCEPT``: fixed device step costs, ms (each >= 0); empty
    or None: the CPU time measured."""
    if not text:
        return DeviceTiming()
    process, prepare, accept = three_values(
        "--device-ms", text, float, "numbers, process,prepare,accept"
    )
    if min(process, prepare, accept) < 0:
        raise ValueError(f"--device-ms {text!r}: costs must be >= 0")
    return DeviceTiming(measured=False, process_ms=process, prepare_ms=prepare, accept_ms=accept)


def tile_qualities(text: str) -> tuple[int, int, int]:
    """``--tile-qualities H,M,L``: three still-codec qualities in 1..100."""
    qualities = three_values(
        "--tile-qualities", text, int, "qualities high,medium,low, e.g. 90,80,30"
    )
    if not all(1 <= q <= 100 for q in qualities):
        raise ValueError(f"--tile-qualities {text!r}: each quality must be in 1..100")
    return qualities
