"""The edge's cost model for the field simulation: how long one model call on a batch takes.

A model call on ``n`` frames takes ``n x frame_ms / speedup(n)``, where ``frame_ms`` is the
profile's per-frame time (times its CIIA share for an accelerated system) and ``speedup(n)`` the
throughput of batches of ``n`` relative to single calls. Where the figures come from:

* a named profile (``edgeis.evaluation.edge_profiles``: agx-xavier, jetson-tx2, desktop-gpu):
  its per-frame time and CIIA share; no batching throughput was published for any of them, so
  ``speedup`` is *assumed* 1 at every size (a batch costs what its frames cost one by one);
* ``bench:PATH``, a ``edgeis bench edge --json`` file measured on the machine that will serve:
  the ``vanilla`` total time per frame, the ``+pruning`` / ``vanilla`` ratio as the CIIA share,
  and the measured frames/s of each batch size over batch 1 as ``speedup`` (sizes between the
  measured ones take the nearest measured size below).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from edgeis.evaluation.edge_profiles import EdgeProfile, resolve_edge_profile, with_ciia

BENCH_PREFIX = "bench:"


@dataclass(frozen=True, kw_only=True)
class EdgeCostModel:
    """Model time of a batch: per-frame ``frame_ms`` (batch 1, no acceleration), the share an
    accelerated frame takes (``ciia_factor``), and the throughput ``speedup`` by batch size
    (1.0 at size 1; sizes absent take the nearest one below). ``source`` says where each
    figure is from."""

    name: str
    frame_ms: float
    ciia_factor: float
    speedup: dict[int, float] = field(default_factory=lambda: {1: 1.0})
    source: str = ""

    def __post_init__(self) -> None:
        if not self.frame_ms > 0 or not self.ciia_factor > 0:
            raise ValueError(f"edge cost {self.name!r}: frame_ms and ciia_factor must be > 0")
        if any(size < 1 or not value > 0 for size, value in self.speedup.items()):
            raise ValueError(f"edge cost {self.name!r}: speedups need sizes >= 1, values > 0")

    def batch_ms(self, size: int, *, accelerated: bool) -> float:
        """Model time of one call on ``size`` frames, ms."""
        if size < 1:
            raise ValueError(f"a batch holds at least one frame, got {size}")
        known = [s for s in self.speedup if s <= size]
        speedup = self.speedup[max(known)] if known else 1.0
        per_frame = self.frame_ms * (self.ciia_factor if accelerated else 1.0)
        return size * per_frame / speedup

    def best_batch(self, limit: int) -> int:
        """The batch size up to ``limit`` with the most frames per second (the smallest of
        equals): batching pays only where the hardware runs batches faster per frame."""
        return max(range(1, limit + 1),
                   key=lambda n: (n / self.batch_ms(n, accelerated=False), -n))  # fmt: skip

    def to_dict(self) -> dict[str, object]:
        return {
            "name": self.name, "frame_ms": self.frame_ms, "ciia_factor": self.ciia_factor,
            "speedup": {str(k): v for k, v in sorted(self.speedup.items())},
            "source": self.source,
        }  # fmt: skip


def from_profile(profile: EdgeProfile) -> EdgeCostModel:
    """A named (or ``ms:N``) profile; batching gains assumed none (see the module docstring)."""
    return EdgeCostModel(
        name=profile.name, frame_ms=profile.model_ms, ciia_factor=profile.ciia_factor,
        source=f"{profile.source}; CIIA {profile.ciia_source}; batching speedup assumed 1",
    )  # fmt: skip


def from_bench(path: Path) -> EdgeCostModel:
    """The cost model an ``edgeis bench edge --json`` file measured (ValueError if it is not
    one)."""
    try:
        data = json.loads(path.read_text())
        variants = {v["name"]: v for v in data["variants"]}
        frame_ms = float(variants["vanilla"]["total_ms"])
        ciia = float(variants["+pruning"]["total_ms"]) / frame_ms
        rows = {int(r["batch"]): float(r["frames_per_s"]) for r in data["batching"]}
        speedup = {size: fps / rows[1] for size, fps in rows.items()}
    except (OSError, ValueError, KeyError, TypeError, ZeroDivisionError) as error:
        raise ValueError(
            f"{path}: not a bench edge JSON with vanilla/+pruning variants and batching rows"
        ) from error
    return EdgeCostModel(
        name=f"bench:{path.name}", frame_ms=frame_ms, ciia_factor=ciia, speedup=speedup,
        source=f"measured by edgeis bench edge: {path}",
    )  # fmt: skip


def resolve_cost_model(spec: str, *, ciia: str = "paper") -> EdgeCostModel:
    """``bench:PATH`` or a profile name (``ciia``: the CIIA share of a named profile, as
    ``edgeis eval --ciia`` takes it)."""
    if spec.startswith(BENCH_PREFIX):
        return from_bench(Path(spec.removeprefix(BENCH_PREFIX)))
    return from_profile(with_ciia(resolve_edge_profile(spec), ciia))
