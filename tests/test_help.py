"""--help shows every default and lists the choices."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def help_text(*args: str) -> str:
    result = subprocess.run([sys.executable, "-m", *args, "--help"], capture_output=True,
                            text=True, timeout=120, env={"COLUMNS": "200", "PATH": ""})  # fmt: skip
    assert result.returncode == 0, result.stderr
    return re.sub(r"\s+", " ", result.stdout)


def test_client_help_shows_defaults_and_the_network_profiles():
    text = help_text("edgeis.client.app")
    for flag, default in (("--seconds", "30.0"), ("--server-wait", "10.0 s"),
                          ("--tracker", "edgeis"), ("--codec", "jpeg-tiles"),
                          ("--max-in-flight", "1"), ("--network", "none")):  # fmt: skip
        after = text.split(f" {flag} ", 1)[1][:220]  # the option's own help
        assert f"default: {default})" in after, (flag, after)
    assert "wifi-5ghz" in text and "lte" in text and "trace:" in text


def test_server_help_shows_defaults():
    text = help_text("edgeis.server.daemon")
    for part in (
        "most requests per model call (default: 4)",
        "(default: 5.0 ms)",
        "(default: 32)",
        "(default: 60.0 requests/s)",
        "--log-level {debug,info,warning,error}",
    ):
        assert part in text, part


@pytest.mark.parametrize(
    ("command", "parts"),
    [
        (
            ("transfer-eval",),
            (
                "frames between edge results (default: 10)",
                "(default: edgeis,eaar,edgeduet,flow,hold)",
            ),
        ),
        (("train",), ("peak AdamW learning rate (default: 0.001)", "(default: 0)")),
        (("bench", "edge"), ("frames of the scene timed (default: 20)", "torch CPU threads")),
        (("demo",), ("--preset {easy,medium,hard}", "(default: medium)")),
    ],
)
def test_subcommand_help_shows_defaults(command, parts):
    text = help_text("edgeis.cli", *command)
    for part in parts:
        assert part in text, part


def test_bench_encode_help_names_no_path_of_this_checkout():
    text = help_text("edgeis.cli", "bench", "encode")
    assert str(ROOT.parent) not in text and "shared/data/davis2016" in text
