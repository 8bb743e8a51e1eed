"""The flags ``edgeis eval`` and ``edgeis field`` share, defined and parsed in one place:
what every compared system sends (``--send-size``, ``--tile-qualities H,M,L``), what answers
the simulated edge (``--segmenter``, ``--weights``) and the fixed device costs (``--device-ms
PROCESS,PREPARE,ACCEPT``). Each mistake is a ValueError naming the flag, for a one-line error."""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TypeVar

from edgeis.client.config import SEND_SIZES
from edgeis.evaluation.field.device import DeviceTiming
from edgeis.evaluation.field.edge import EdgeModel
from edgeis.evaluation.systems import SystemSpec
from edgeis.server.config import SegmenterConfig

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


def add_device_ms_argument(parser: argparse.ArgumentParser, *, default: str = "") -> None:
    """``--device-ms``, parsed by ``device_timing``; ``default`` empty: the CPU time measured."""
    shown = default or "the CPU time measured here"
    parser.add_argument("--device-ms", default=default, metavar="PROCESS,PREPARE,ACCEPT",
                        help="fixed device step costs, ms (deterministic; empty: measured) "
                        f"(default: {shown})")  # fmt: skip


def tile_qualities(text: str) -> tuple[int, int, int]:
    """``--tile-qualities H,M,L``: three still-codec qualities in 1..100."""
    qualities = three_values(
        "--tile-qualities", text, int, "qualities high,medium,low, e.g. 90,80,30"
    )
    if not all(1 <= q <= 100 for q in qualities):
        raise ValueError(f"--tile-qualities {text!r}: each quality must be in 1..100")
    return qualities


def add_system_arguments(parser: argparse.ArgumentParser) -> None:
    """``--send-size`` and ``--tile-qualities``: how every compared system sends its frames."""
    parser.add_argument("--send-size", choices=SEND_SIZES, default=None,
                        help="frames at the model's input size while the uplink holds results "
                        "back (auto), always at that size, or as captured, for every system "
                        "(edgeis-client --send-size; default: each system's own)")  # fmt: skip
    parser.add_argument("--tile-qualities", metavar="H,M,L",
                        help="the region codecs' tile qualities (high, medium, low) for every "
                        "system (edgeis-client --encoding-high/-medium/-low; default: the "
                        "client's)")  # fmt: skip


def systems_from_args(systems: Sequence[SystemSpec], args: argparse.Namespace) -> list[SystemSpec]:
    """``systems`` with ``--send-size`` and ``--tile-qualities`` applied to each."""
    changes: dict[str, object] = {}
    if args.send_size is not None:
        changes["send_size"] = args.send_size
    if args.tile_qualities is not None:
        changes["tile_qualities"] = tile_qualities(args.tile_qualities)
    return [dataclasses.replace(s, **changes) for s in systems]


def add_segmenter_arguments(parser: argparse.ArgumentParser) -> None:
    """``--segmenter`` and ``--weights``: what answers the simulated edge's requests."""
    parser.add_argument("--segmenter", choices=("oracle", "maskrcnn"), default="oracle",
                        help="what the simulated edge answers with: the ground truth of each "
                        "frame, or the server's Mask R-CNN run on the frame as the device "
                        "encoded it (its coding, send size and priors count; slower to run) "
                        "(default oracle)")  # fmt: skip
    parser.add_argument("--weights", type=Path,
                        help="with --segmenter maskrcnn: this checkpoint (default: the "
                        "bundled model)")  # fmt: skip


def edge_model_from_args(args: argparse.Namespace) -> EdgeModel | None:
    """The ``EdgeModel`` of ``--segmenter`` / ``--weights``; None for the oracle."""
    if args.segmenter == "oracle":
        if args.weights is not None:
            raise ValueError("--weights needs --segmenter maskrcnn")
        return None
    if args.weights is not None and not args.weights.is_file():
        raise ValueError(f"--weights {args.weights}: no such file")
    return EdgeModel(segmenter=SegmenterConfig(weights=args.weights))
