"""``edgeis bench NAME``: the benchmark commands, each loaded only when it runs.

``edge`` (``edgeis.bench.edge``: contour-instructed inference, paper IV) and ``encode``
(``edgeis.bench.encode``: region-quality frame encoding and reply sizes, paper V); neither
imports the other.
"""

from __future__ import annotations

import argparse
import importlib
from dataclasses import dataclass


@dataclass(frozen=True)
class Bench:
    """A benchmark subcommand: its module, the function adding its flags, the one running it."""

    module: str
    add_arguments: str
    run: str
    help: str


BENCHES: dict[str, Bench] = {
    "encode": Bench(
        "edgeis.bench.encode",
        "add_encode_arguments",
        "bench_encode",
        "region-quality frame encoding and reply sizes (V)",
    ),
    "edge": Bench(
        "edgeis.bench.edge",
        "add_edge_arguments",
        "bench_edge",
        "contour-instructed edge inference (paper IV)",
    ),
}


def add_bench_arguments(parser: argparse.ArgumentParser) -> None:
    """``edgeis bench`` flags: the benchmark's name as a subcommand, then its own flags."""
    benches = parser.add_subparsers(dest="bench", required=True)
    shown = {"formatter_class": parser.formatter_class}  # the defaults in --help, as edgeis's
    for name, bench in BENCHES.items():
        subparser = benches.add_parser(name, help=bench.help, **shown)
        getattr(importlib.import_module(bench.module), bench.add_arguments)(subparser)


def run_bench(args: argparse.Namespace) -> int:
    """Run the benchmark ``args.bench`` names."""
    bench = BENCHES[args.bench]
    return int(getattr(importlib.import_module(bench.module), bench.run)(args))
