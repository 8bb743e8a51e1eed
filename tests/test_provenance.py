"""Results carry their provenance: command, CPU model, cores, date."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

from edgeis.provenance import (
    CPU_FLAGS,
    cpu_id,
    cpu_model,
    main,
    provenance,
    stamp,
    usable_cores,
)


def test_provenance_names_command_cpu_cores_and_date():
    record = provenance(["bench", "edge", "--frames", "12", "--json", "a b.json"])
    assert record["command"] == "edgeis bench edge --frames 12 --json 'a b.json'"
    assert record["cpu"] == cpu_model() and record["cpu"]
    assert record["cores"] == usable_cores() >= 1
    assert len(record["date"]) == 10 and record["time_utc"].endswith("Z")
    assert record["cpu_id"] == cpu_id() and record["cpu_id"]
    assert record["libraries"]["numpy"] == np.__version__
    assert record["libraries"]["opencv-python-headless"] is not None


def test_the_cpu_id_names_family_model_and_vector_extensions():
    identity = cpu_id()
    if "family" in identity:  # Linux on x86: /proc/cpuinfo has the numbers
        assert " model " in identity and "stepping" in identity
        assert identity.rsplit("; ", 1)[1].split()[0] in (*CPU_FLAGS, "none")


def test_stamp_adds_once_and_leaves_other_files_alone(tmp_path):
    path = tmp_path / "r.json"
    path.write_text(json.dumps({"rows": [1, 2]}))
    assert stamp(path, {"command": "first"})
    assert stamp(path, {"command": "second"})  # an existing record is kept
    data = json.loads(path.read_text())
    assert data == {"rows": [1, 2], "provenance": {"command": "first"}}
    assert "\n" not in path.read_text().strip()  # compact stays compact
    lines = tmp_path / "t.jsonl"
    lines.write_text('{"a": 1}\n{"a": 2}\n')
    assert not stamp(lines, {"command": "x"}) and lines.read_text() == '{"a": 1}\n{"a": 2}\n'


def test_an_edgeis_command_stamps_its_json(tmp_path):
    out = tmp_path / "transfer.json"
    args = ["transfer-eval", "--dataset", "synthetic:easy", "--frames", "12", "--trackers",
            "hold", "--json", str(out)]  # fmt: skip
    result = subprocess.run([sys.executable, "-m", "edgeis.cli", *args], capture_output=True,
                            text=True, timeout=300)  # fmt: skip
    assert result.returncode == 0, result.stderr
    data = json.loads(out.read_text())
    assert data["results"] and data["provenance"]["command"].startswith("edgeis transfer-eval")


def test_running_a_printing_tool_through_provenance(tmp_path):
    out = tmp_path / "model.json"
    code = main([str(out), "--", sys.executable, "-c", "print('{\"mean_iou\": 0.9}')"])
    assert code == 0
    data = json.loads(out.read_text())
    assert data["mean_iou"] == 0.9 and data["provenance"]["command"].startswith("python -c")
    assert main([str(tmp_path / "x.json"), "--", sys.executable, "-c", "print('[1]')"]) == 1
