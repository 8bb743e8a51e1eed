"""deploy/: the zenoh JSON5 files load in zenoh, the TOML files in our loaders, and the
systemd units start console scripts this package installs."""

from __future__ import annotations

import configparser
import tomllib
from pathlib import Path

import pytest
import zenoh

from edgeis.client.config import load_client_config
from edgeis.server.config import load_server_config

ROOT = Path(__file__).resolve().parents[1]
DEPLOY = ROOT / "deploy"


@pytest.mark.parametrize("path", sorted((DEPLOY / "zenoh").glob("*.json5")), ids=lambda p: p.name)
def test_zenoh_configs_parse_in_zenoh(path):
    config = zenoh.Config.from_file(str(path))
    assert config.get_json("mode").strip('"') in {"router", "peer", "client"}


def test_router_and_device_roles():
    router = zenoh.Config.from_file(str(DEPLOY / "zenoh" / "router.json5"))
    device = zenoh.Config.from_file(str(DEPLOY / "zenoh" / "device-peer.json5"))
    server = zenoh.Config.from_file(str(DEPLOY / "zenoh" / "edge-server.json5"))
    assert router.get_json("mode") == '"router"'
    assert device.get_json("scouting/gossip/enabled") == "false"  # one link, the router
    assert server.get_json("mode") == '"client"'  # routers relay for clients, not peer meshes


def test_two_server_site_configs_load():
    ids = []
    for path in sorted((DEPLOY / "site-two-servers").glob("edge-*.toml")):
        config = load_server_config(path)
        assert config.zenoh.mode == "client" and config.zenoh.connect
        ids.append(config.server_id)
    assert ids == ["edge-0", "edge-1"]
    device = load_client_config(DEPLOY / "site-two-servers" / "device.toml")
    assert device.server_id is None  # chooses by liveliness and load


def _console_scripts() -> set[str]:
    with (ROOT / "pyproject.toml").open("rb") as file:
        return set(tomllib.load(file)["project"]["scripts"])


@pytest.mark.parametrize(
    "unit", sorted((DEPLOY / "systemd").glob("edgeis-*.service")), ids=lambda p: p.name
)
def test_systemd_units_start_installed_console_scripts(unit):
    parser = configparser.ConfigParser(interpolation=None, strict=False)
    parser.read(unit)
    for section in ("Unit", "Service", "Install"):
        assert parser.has_section(section), f"{unit.name} has no [{section}]"
    program = Path(parser["Service"]["ExecStart"].split()[0]).name
    assert program in _console_scripts(), f"{unit.name} starts {program}, not a console script"


def test_field_launcher_runs_the_load_test():
    text = (DEPLOY / "field-8.sh").read_text()
    assert "loadtest --clients 8 --mix wifi-5ghz:5,lte:3" in text


def _verifiable_copy(tmp_path: Path) -> Path:
    """deploy/systemd copied with the programs it starts pointed at ones that exist here (this
    venv's console scripts, /bin/true for zenohd), and the client template as one instance."""
    import shutil
    import sys

    units = tmp_path / "units"
    shutil.copytree(DEPLOY / "systemd", units)
    bin_dir = Path(sys.executable).parent
    for unit in units.glob("*.service"):
        text = unit.read_text()
        text = text.replace("/opt/edgeis/.venv/bin/", f"{bin_dir}/")
        text = text.replace("/usr/bin/zenohd", shutil.which("true") or "/bin/true")
        unit.write_text(text)
    template = units / "edgeis-client@.service"
    shutil.copy(template, units / "edgeis-client@glasses-1.service")
    return units


def test_systemd_units_pass_systemd_analyze_verify(tmp_path):
    import os
    import shutil
    import subprocess

    analyze = shutil.which("systemd-analyze")
    if analyze is None:
        pytest.skip("systemd-analyze is not installed")
    units = _verifiable_copy(tmp_path)
    names = ["edgeis-server.service", "zenohd.service", "edgeis-client@glasses-1.service"]
    env = {**os.environ, "SYSTEMD_UNIT_PATH": f"{units}:"}
    result = subprocess.run([analyze, "verify", *(str(units / n) for n in names)],
                            capture_output=True, text=True, env=env, timeout=60)  # fmt: skip
    problems = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode == 0 and not problems, result.stderr


def test_units_and_container_name_paths_that_exist_or_are_installed():
    client = (DEPLOY / "systemd" / "edgeis-client@.service").read_text()
    assert "{time}" in client  # one report per run, not one overwritten every hour
    zenohd = (DEPLOY / "systemd" / "zenohd.service").read_text()
    assert "ExecStart=/usr/bin/zenohd" in zenohd and "apt install zenoh" in zenohd
    container = (DEPLOY / "Containerfile.edge").read_text()
    assert "--weights /models/model.pt" in container and ":/models/model.pt:ro" in container


def test_client_report_path_gets_the_run_start_time():
    import time

    from edgeis.client.app import run_path

    started = time.strptime("2026-12-21 19:05:01", "%Y-%m-%d %H:%M:%S")
    path = run_path(Path("/var/lib/edgeis/report-g1-{time}.json"), started)
    assert path == Path("/var/lib/edgeis/report-g1-20261221T190501Z.json")
    assert run_path(Path("r.json"), started) == Path("r.json")


def test_the_gpu_check_runs_commands_the_cli_takes():
    """Every edgeis command of deploy/gpu-check.sh parses (the script runs where no test can)."""
    import shlex

    from edgeis.cli import build_parser

    text = (DEPLOY / "gpu-check.sh").read_text().replace("\\\n", " ")
    values = {'"$py"': "python3", '"$device"': "cuda", '"$out': '"out', '"$seconds"': "30",
              '"$frames"': "20"}  # fmt: skip
    commands = []
    for line in text.splitlines():
        if line.startswith('"$py" -m edgeis.cli '):
            for name, value in values.items():
                line = line.replace(name, value)
            commands.append(shlex.split(line)[3:])
    assert [c[0] for c in commands] == ["bench", "bench", "loadtest"]
    for argv in commands:
        args = build_parser(argv).parse_args(argv)
        assert getattr(args, "device", None) == "cuda" or args.server_device == "cuda"
