"""``edgeis``: the project's command line (``edgeis demo`` runs the main job).

Each subcommand lives in its own module, imported only when that subcommand runs, so that
``edgeis demo`` does not pay for importing torch.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from edgeis.provenance import provenance, stamp
from edgeis.runtime import LOG_LEVELS, CommandParser, setup_logging


@dataclass(frozen=True)
class Command:
    """A subcommand: its module, the function adding its flags, the function running it."""

    module: str
    add_arguments: str
    run: str
    help: str


COMMANDS: dict[str, Command] = {
    "demo": Command(
        "edgeis.demo", "add_demo_arguments", "demo", "a server and devices on loopback"
    ),
    "train": Command(
        "edgeis.training.command",
        "add_train_arguments",
        "train_command",
        "train the compact Mask R-CNN",
    ),
    "bench": Command(
        "edgeis.bench.command",
        "add_bench_arguments",
        "run_bench",
        "benchmarks (edge: paper IV; encode: paper V)",
    ),
    "transfer-eval": Command(
        "edgeis.evaluation.transfer_eval",
        "add_transfer_eval_arguments",
        "transfer_eval",
        "mask transfer accuracy of the trackers",
    ),
    "accel-eval": Command(
        "edgeis.evaluation.accel_eval",
        "add_accel_eval_arguments",
        "accel_eval",
        "contour-instructed inference on full sequences against the stock model",
    ),
    "loadtest": Command(
        "edgeis.loadtest.command",
        "add_loadtest_arguments",
        "loadtest",
        "the field load test: N devices, edge servers, ramp",
    ),
    "field": Command(
        "edgeis.evaluation.field.command",
        "add_field_arguments",
        "field_command",
        "a field of devices sharing edge servers, on a virtual clock",
    ),
    "eval": Command(
        "edgeis.evaluation.eval_command",
        "add_eval_arguments",
        "eval_command",
        "the paper's experiments: systems x networks, sim or live",
    ),
    "report": Command(
        "edgeis.report",
        "add_report_arguments",
        "report_command",
        "docs/results.md from the results' JSON files",
    ),
}


class DefaultsHelpFormatter(argparse.HelpFormatter):
    """Help that shows each option's default: "(default: X)" is added to an option's help
    unless it already speaks of its default or has none (None, False, "")."""

    def __init__(
        self, prog: str, indent_increment: int = 2, max_help_position: int = 32,
        width: int | None = None,
    ) -> None:  # fmt: skip
        super().__init__(prog, indent_increment, max_help_position, width)

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        unset = default is None or default is False or default == "" or default == argparse.SUPPRESS
        shown = not unset and action.option_strings
        if shown and "default" not in text and not isinstance(action, argparse._HelpAction):
            text = f"{text} (default: %(default)s)".lstrip()
        return text


def build_parser(argv: Sequence[str]) -> argparse.ArgumentParser:
    """The parser; only the subcommand named in ``argv`` (if any) gets its flags loaded."""
    parser = CommandParser(
        prog="edgeis", description=__doc__.split("\n")[0], formatter_class=DefaultsHelpFormatter
    )
    parser.add_argument("--log-level", default="warning", choices=LOG_LEVELS)
    commands = parser.add_subparsers(dest="command", required=True)
    chosen = next((word for word in argv if word in COMMANDS), None)
    for name, command in COMMANDS.items():
        subparser = commands.add_parser(
            name, help=command.help, description=command.help,
            formatter_class=DefaultsHelpFormatter,
        )  # fmt: skip
        if name == chosen:
            module = importlib.import_module(command.module)
            getattr(module, command.add_arguments)(subparser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser(argv).parse_args(argv)
    setup_logging(args.log_level)
    command = COMMANDS[args.command]
    run = getattr(importlib.import_module(command.module), command.run)
    record = provenance(argv)
    try:
        code = int(run(args))
    except (ValueError, OSError) as error:
        print(f"edgeis {args.command}: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C: the command's children are stopped on the way out
        print(f"edgeis {args.command}: interrupted", file=sys.stderr)
        return 130
    json_path = getattr(args, "json", None)
    if code == 0 and json_path and str(json_path) != "-":
        stamp(Path(json_path), record)  # the command, CPU, cores and date beside the results
    return code


if __name__ == "__main__":
    raise SystemExit(main())
