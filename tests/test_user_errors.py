"""Every failure a user can cause is one line on stderr and a non-zero exit, no traceback."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from tests.helpers import free_endpoint, reaped

PY = sys.executable


def run(*args: str, timeout: float = 90) -> subprocess.CompletedProcess[str]:
    return subprocess.run([PY, "-m", *args], capture_output=True, text=True, timeout=timeout)


def assert_one_line_error(result: subprocess.CompletedProcess[str], *words: str) -> None:
    """Exit non-zero, no traceback, and one line of stderr (past log lines) with ``words``."""
    assert result.returncode != 0, result.stderr
    assert "Traceback" not in result.stderr, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    errors = [line for line in lines if line.startswith(("edgeis-", "edgeis "))]
    assert len(errors) == 1, result.stderr
    for word in words:
        assert word in errors[0], errors[0]


def test_server_with_its_listen_port_in_use():
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        result = run("edgeis.server.daemon", "--segmenter", "oracle", "--listen",
                     f"tcp/127.0.0.1:{port}")  # fmt: skip
    assert_one_line_error(result, "cannot open the zenoh session", "Address already in use")
    assert ".rs:" not in result.stderr  # zenoh's Rust source locations are left out
    assert result.returncode == 2


def test_server_with_a_corrupt_weights_file(tmp_path):
    weights = tmp_path / "model.pt"
    weights.write_bytes(b"not a checkpoint" * 100)
    result = run("edgeis.server.daemon", "--weights", str(weights), "--listen", free_endpoint())
    assert_one_line_error(result, "model.pt is not a readable torch checkpoint")


@pytest.mark.parametrize(
    ("toml", "words"),
    [
        ("max_batch = 2.5", ("server.toml: max_batch must be an integer",)),
        ("queue_capacity = true", ("server.toml: queue_capacity must be an integer",)),
        ('max_batch = "x"', ("server.toml: max_batch must be an integer, got 'x'",)),
    ],
)
def test_server_config_errors_are_one_line_naming_the_file(tmp_path, toml, words):
    path = tmp_path / "server.toml"
    path.write_text(toml + "\n")
    result = run("edgeis.server.daemon", "--config", str(path), timeout=60)
    assert_one_line_error(result, *words)
    assert "usage:" not in result.stderr


def test_client_config_error_and_bad_flags(tmp_path):
    path = tmp_path / "client.toml"
    path.write_text('[encoding]\ntile_size = "big"\n')
    result = run("edgeis.client.app", "--config", str(path), timeout=60)
    assert_one_line_error(result, "client.toml: [encoding] tile_size must be an integer")
    negative = run("edgeis.client.app", "--seconds", "-1", timeout=60)
    assert negative.returncode == 2 and "must be a number > 0, got -1" in negative.stderr
    assert "Traceback" not in negative.stderr


def test_client_requiring_a_server_that_is_not_there_exits_3():
    endpoint = free_endpoint()
    started = time.monotonic()
    result = run("edgeis.client.app", "--seconds", "30", "--server-wait", "1", "--connect",
                 endpoint, "--require-server", "--quiet", "--source", "synthetic:easy")  # fmt: skip
    assert time.monotonic() - started < 25  # it gave up after the wait, not the run
    assert_one_line_error(result, "no edge server found on", endpoint, "within 1 s")
    assert result.returncode == 3


def test_client_without_a_server_names_the_endpoint_it_waits_on(tmp_path):
    endpoint = free_endpoint()
    result = run("edgeis.client.app", "--seconds", "2", "--server-wait", "0.5", "--connect",
                 endpoint, "--source", "synthetic:easy", "--status-every", "1")  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert f"looking for an edge server on {endpoint}" in result.stderr
    assert f"server none (waiting on {endpoint})" in result.stderr  # the status line
    assert f"no edge server answered during the run (looked on {endpoint})" in result.stderr
    assert "frames with no server" in result.stdout and "{" not in result.stdout  # the table


def test_ctrl_c_on_the_client_writes_its_report(tmp_path):
    out = tmp_path / "report.json"
    command = [PY, "-m", "edgeis.client.app", "--seconds", "60", "--server-wait", "0",
               "--connect", free_endpoint(), "--source", "synthetic:easy", "--json", str(out),
               "--quiet"]  # fmt: skip
    with reaped(command) as device:
        deadline = time.monotonic() + 60
        time.sleep(6)  # past its start-up: it is capturing frames
        device.send_signal(signal.SIGINT)
        stdout, stderr = device.communicate(timeout=max(1.0, deadline - time.monotonic()))
    assert device.returncode == 0, stderr
    assert "Traceback" not in stderr and "stopped after" in stderr
    import json

    report = json.loads(out.read_text())
    assert report["frames"] > 0 and 0 < report["seconds"] < 30
    assert "frames" in stdout


def test_demo_refuses_a_port_another_server_holds():
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        result = run("edgeis.cli", "demo", "--port", str(port), "--seconds", "1", timeout=60)
    assert_one_line_error(result, f"port {port} is in use")


@pytest.mark.parametrize("module", ["edgeis.server.daemon", "edgeis.client.app"])
def test_a_missing_zenoh_config_file_is_named(tmp_path, module):
    missing = tmp_path / "nope.json5"
    result = run(module, "--zenoh-config", str(missing), "--seconds" if "client" in module
                 else "--quiet", *(["1"] if "client" in module else []), timeout=60)  # fmt: skip
    assert_one_line_error(result, f"--zenoh-config {missing}: no such file")


def test_demo_whose_server_cannot_start_says_so_at_once(tmp_path):
    weights = tmp_path / "broken.pt"
    weights.write_bytes(b"\x00" * 100)
    started = time.monotonic()
    result = run("edgeis.cli", "demo", "--weights", str(weights), "--seconds", "5", timeout=120)
    assert time.monotonic() - started < 60  # not the devices' 60 s wait for a server
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "broken.pt is not a readable torch checkpoint" in result.stderr  # the server's line
    assert "edgeis demo: the server exited (status 2) while the devices ran" in result.stderr


def test_ctrl_c_on_the_server_while_it_loads_its_model_is_one_line():
    command = [PY, "-m", "edgeis.server.daemon", "--listen", free_endpoint()]
    with reaped(command) as server:
        time.sleep(6)  # past the imports; building the model: no signal handler yet, or served
        server.send_signal(signal.SIGINT)
        _, stderr = server.communicate(timeout=60)
    assert "Traceback" not in stderr, stderr
    # interrupted while starting, or a clean shutdown
    assert server.returncode in (0, 130), (server.returncode, stderr)


def test_ctrl_c_while_the_server_times_its_batches_stops_it_there(tmp_path):
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path)}  # no calibration cached: it measures
    command = [PY, "-m", "edgeis.server.daemon", "--listen", free_endpoint(), "--max-batch", "8"]
    with reaped(command, env=env) as server:
        assert server.stderr is not None
        started = ""
        while "timing the model in batches" not in started:
            line = server.stderr.readline()
            assert line, f"the server exited before timing its batches: {started}"
            started += line
        server.send_signal(signal.SIGINT)
        _, stderr = server.communicate(timeout=60)
    assert server.returncode == 130, stderr
    assert stderr.strip() == "edgeis-server: interrupted while starting"
    assert not (tmp_path / "edgeis" / "batch-calibration.json").exists()  # it did not finish


@pytest.mark.parametrize(
    ("module", "argv", "words"),
    [
        ("edgeis.client.app", ["--seconds", "-1"], ["edgeis-client", "--seconds", "> 0", "--help"]),
        ("edgeis.server.daemon", ["--max-batch", "abc"], ["edgeis-server", "--max-batch", "'abc'"]),
        ("edgeis.cli", ["transfer-eval", "--interval", "x"], ["edgeis transfer-eval", "'x'"]),
        ("edgeis.cli", ["nope"], ["invalid choice", "'nope'", "edgeis --help"]),
    ],
)
def test_a_mistyped_flag_is_one_line_not_the_usage_text(module, argv, words, capsys):
    main = __import__(module, fromlist=["main"]).main
    with pytest.raises(SystemExit) as stopped:
        main(argv)
    assert stopped.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "usage:" not in err, err
    for word in words:
        assert word in err, err


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["eval", "--weights", "w.pt"], ["edgeis eval", "--weights needs --segmenter maskrcnn"]),
        (["eval", "--segmenter", "maskrcnn", "--weights", "missing.pt"],
         ["edgeis eval", "missing.pt: no such file"]),
        (["eval", "--segmenter", "maskrcnn", "--mode", "live"],
         ["edgeis eval", "runs in sim mode"]),
        (["eval", "--tile-qualities", "90,80"], ["edgeis eval", "three qualities"]),
        (["eval", "--device-ms", "15,9"], ["edgeis eval", "--device-ms '15,9': expected three"]),
        (["field", "--tile-qualities", "90,80,300", "--json", "f.json"],
         ["edgeis field", "in 1..100"]),
        (["field", "--first-seed", "-1", "--json", "f.json"],
         ["edgeis field", "--first-seed -1: must be >= 0"]),
        (["field", "--segmenter", "maskrcnn", "--weights", "corrupt.pt", "--devices", "1",
          "--seconds", "1", "--systems", "edgeis", "--json", "f.json"],
         ["edgeis field", "corrupt.pt is not a readable torch checkpoint"]),
    ],
)  # fmt: skip
def test_a_simulated_edge_or_system_override_that_cannot_run_is_one_line(tmp_path, argv, words):
    (tmp_path / "corrupt.pt").write_bytes(b"not a checkpoint" * 100)
    result = subprocess.run(
        [PY, "-m", "edgeis.cli", *argv], capture_output=True, text=True, timeout=120,
        cwd=tmp_path,
    )  # fmt: skip
    assert_one_line_error(result, *words)
    assert not (tmp_path / "f.json").exists()
