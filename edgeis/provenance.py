"""Where a result came from: the command line, the CPU, its cores and the date.

Every ``--json`` document an ``edgeis`` command writes gets a ``provenance`` object, so that a
figure quoted from it (``edgeis report``, ``docs/results.md``) names the run that produced it::

    {"command": "edgeis bench edge --frames 12", "cpu": "Intel(R) Xeon(R) Processor @ 2.60GHz",
     "cores": 2, "date": "2026-12-21", "time_utc": "2026-12-21T19:10:00Z", "edgeis": "0.1.0",
     "python": "3.11.7", "load_1m": 0.12}

``cores`` is the number this process may run on (its CPU affinity), not the host's total;
``load_1m`` the host's load average as the run started (other work on a shared host slows
timings down). ``cpu_id`` (the CPU's family and model numbers and the vector extensions the
libraries dispatch on) and ``libraries`` (the versions of the numerical libraries) tell apart
hosts that a virtual machine's model name does not ("AMD EPYC"): the vision and tensor
libraries' floating-point results can differ between CPUs and versions, and a mask chained over
many frames carries such a difference, so a figure repeats exactly only on the same ``cpu_id``
and ``libraries``.
"""

from __future__ import annotations

import json
import os
import platform
import shlex
import time
from collections.abc import Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

KEY = "provenance"


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``; elsewhere ``platform.processor()``)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as cpuinfo:
            for line in cpuinfo:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass  # not Linux: the platform module's answer below
    return platform.processor() or platform.machine() or "unknown"


CPU_FLAGS = ("avx2", "avx512f", "avx512_bf16", "amx_tile")  # the kernels' dispatch levels
LIBRARIES = ("numpy", "opencv-python-headless", "torch", "torchvision", "eclipse-zenoh")


def cpu_id() -> str:
    """The CPU's vendor, family, model and stepping numbers and which of CPU_FLAGS it has
    (``/proc/cpuinfo``; elsewhere ``platform.machine()``)."""
    fields: dict[str, str] = {}
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as cpuinfo:
            for line in cpuinfo:
                if not line.strip():
                    break  # the first processor's block is enough
                name, _, value = line.partition(":")
                fields[name.strip().lower()] = value.strip()
    except OSError:
        pass  # not Linux: the platform module's answer below
    if "cpu family" not in fields:
        return platform.machine() or "unknown"
    flags = set(fields.get("flags", "").split())
    present = [flag for flag in CPU_FLAGS if flag in flags]
    return (f"{fields.get('vendor_id', '?')} family {fields['cpu family']} model "
            f"{fields.get('model', '?')} stepping {fields.get('stepping', '?')}; "
            f"{' '.join(present) or 'none of ' + ' '.join(CPU_FLAGS)}")  # fmt: skip


def library_versions() -> dict[str, str | None]:
    """The installed version of each of LIBRARIES (None where it is not installed)."""
    versions: dict[str, str | None] = {}
    for name in LIBRARIES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def usable_cores() -> int:
    """CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # no affinity call on this platform
        return os.cpu_count() or 1


def provenance(argv: Sequence[str], *, program: str = "edgeis") -> dict[str, Any]:
    """The provenance of a run of ``program argv`` starting now."""
    try:
        version = metadata.version("edgeis")
    except metadata.PackageNotFoundError:
        version = "unknown"
    now = time.gmtime()
    return {
        "command": shlex.join([program, *argv]),
        "cpu": cpu_model(),
        "cpu_id": cpu_id(),
        "cores": usable_cores(),
        "date": time.strftime("%Y-%m-%d", now),
        "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", now),
        "edgeis": version,
        "python": platform.python_version(),
        "load_1m": round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else None,
        "libraries": library_versions(),
    }


def stamp(path: Path, record: dict[str, Any]) -> bool:
    """Add ``record`` as the ``provenance`` of the JSON object in ``path`` (kept when it has one
    already); False when the file holds no JSON object (left as it is)."""
    try:
        text = path.read_text(encoding="utf-8")
        document = json.loads(text)
    except (OSError, ValueError):
        return False
    if not isinstance(document, dict):
        return False
    document.setdefault(KEY, record)
    tmp = path.with_name(path.name + ".tmp")
    indent = 2 if "\n" in text.strip() else None  # as the command wrote it: pretty or compact
    tmp.write_text(json.dumps(document, indent=indent) + "\n", encoding="utf-8")
    os.replace(tmp, path)
    return True


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m edgeis.provenance OUT.json -- COMMAND ...``: run COMMAND, write what it prints
    (a JSON object) to OUT.json with its provenance; for tools that print their results."""
    import subprocess
    import sys

    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) < 3 or args[1] != "--":
        print("usage: python -m edgeis.provenance OUT.json -- COMMAND ...", file=sys.stderr)
        return 2
    out, command = Path(args[0]), args[2:]
    is_python = Path(command[0]).name.startswith("python")  # this venv's or another's
    shown = ["python", *command[1:]] if is_python else command
    record = provenance(shown[1:], program=shown[0])
    result = subprocess.run(command, stdout=subprocess.PIPE, check=False)
    if result.returncode != 0:
        return result.returncode
    out.write_bytes(result.stdout)
    if not stamp(out, record):
        print(f"python -m edgeis.provenance: {command[0]} did not print a JSON object",
              file=sys.stderr)  # fmt: skip
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
