"""Named edge profiles: how long the edge's Mask R-CNN takes per frame, for the simulation.

=============  ===========  ===================================================================
profile        ms / frame   source
=============  ===========  ===================================================================
desktop-gpu    90           torchvision's published runtime table (docs ``models.rst``, "Runtime
                            characteristics", torchvision 0.5): Mask R-CNN ResNet-50-FPN test
                            time 0.0903 s per image on a V100, batch 1, post-processing and mask
                            pasting included.
jetson-tx2     400          the edgeIS paper's own server (Sec. VI-A: Mask R-CNN on an Nvidia
                            Jetson TX2), Fig. 2b: "Mask RCNN (0.92 IoU with 400ms delay)".
agx-xavier     190          *derived*: the TX2's 400 ms x 0.67 / 1.41, the peak-FP32 ratio of
                            the TX2's 256-core Pascal GPU at 1.30 GHz to the Xavier's 512-core
                            Volta GPU at 1.377 GHz (NVIDIA module data sheets); a ratio of data
                            sheet peaks, not a measurement (TensorRT / FP16 do better).
this-machine   measured     the compact Mask R-CNN (``edgeis.server.models.compact``) timed on
                            this host's CPU, median of a few 640x480 frames.
=============  ===========  ===================================================================

Systems with the contour-instructed inference acceleration (CIIA) run at a stated share of the
profile's time (``--ciia``): by default ``CIIA_LATENCY_FACTOR``, the paper's claim (Fig. 14: the
acceleration "reduces the latency by 48%", Sec. VI-E-2), or ``bench:PATH``, the total-time ratio
of the ``+pruning`` variant to ``vanilla`` that ``edgeis bench edge --json PATH`` measured for
this project's model (on a CPU it saves far less: docs/design-notes.md). The eval JSON records
which one was used.
"""

from __future__ import annotations

import dataclasses
import json
import statistics
import time
from dataclasses import dataclass
from pathlib import Path

CIIA_LATENCY_FACTOR = 0.52
CIIA_PAPER_SOURCE = "paper Fig. 14: -48%"


@dataclass(frozen=True, kw_only=True)
class EdgeProfile:
    """An edge node: ``model_ms`` per frame (batches of one), and where the figure comes from;
    ``ciia_factor``: the share of it an accelerated (CIIA) frame takes, and its source."""

    name: str
    model_ms: float
    source: str
    ciia_factor: float = CIIA_LATENCY_FACTOR
    ciia_source: str = CIIA_PAPER_SOURCE

    def latency_ms(self, *, accelerated: bool) -> float:
        """Model time of one frame, ms, with or without CIIA."""
        return self.model_ms * (self.ciia_factor if accelerated else 1.0)


PUBLISHED: dict[str, EdgeProfile] = {
    "desktop-gpu": EdgeProfile(
        name="desktop-gpu", model_ms=90.0, source="torchvision runtime table, R50-FPN on a V100"
    ),
    "agx-xavier": EdgeProfile(
        name="agx-xavier", model_ms=190.0, source="derived: TX2 400 ms x peak FP32 ratio"
    ),
    "jetson-tx2": EdgeProfile(
        name="jetson-tx2", model_ms=400.0, source="edgeIS paper Fig. 2b, its TX2 server"
    ),
}
EDGE_PROFILE_NAMES: tuple[str, ...] = (*PUBLISHED, "this-machine")


def measure_this_machine(frames: int = 3) -> EdgeProfile:
    """Time the compact Mask R-CNN (random weights: timing only) on this CPU, 640x480 frames."""
    import torch

    from edgeis.server.models.compact import build_compact_maskrcnn

    torch.manual_seed(0)
    model = build_compact_maskrcnn(num_classes=5).eval()
    image = torch.rand(3, 480, 640)
    times = []
    with torch.inference_mode():
        model([image])  # warm-up
        for _ in range(frames):
            started = time.perf_counter()
            model([image])
            times.append((time.perf_counter() - started) * 1e3)
    return EdgeProfile(
        name="this-machine",
        model_ms=statistics.median(times),
        source=f"measured: compact Mask R-CNN on this CPU, median of {frames} frames",
    )


def resolve_edge_profile(spec: str) -> EdgeProfile:
    """A profile by name, or ``ms:<value>`` for a fixed figure (ValueError if unknown)."""
    if spec in PUBLISHED:
        return PUBLISHED[spec]
    if spec == "this-machine":
        return measure_this_machine()
    if spec.startswith("ms:"):
        return EdgeProfile(name=spec, model_ms=float(spec[3:]), source="given on the command line")
    raise ValueError(f"unknown edge profile {spec!r}; known: {EDGE_PROFILE_NAMES} or ms:<value>")


def with_ciia(profile: EdgeProfile, spec: str) -> EdgeProfile:
    """``profile`` with the CIIA factor ``spec`` names: ``paper`` (the paper's 0.52),
    ``bench:PATH`` (``+pruning`` total ms / ``vanilla`` total ms of a ``bench edge`` JSON) or a
    number in (0, 1] (a given share: what an acceleration of that size would buy)."""
    if spec == "paper":
        return dataclasses.replace(
            profile, ciia_factor=CIIA_LATENCY_FACTOR, ciia_source=CIIA_PAPER_SOURCE
        )
    if not spec.startswith("bench:"):
        try:
            given = float(spec)
        except ValueError:
            raise ValueError(
                f"unknown CIIA factor {spec!r}: give 'paper', 'bench:PATH' or a share in (0, 1]"
            ) from None
        if not 0.0 < given <= 1.0:
            raise ValueError(f"CIIA factor {spec!r}: a share of the model time, in (0, 1]")
        return dataclasses.replace(
            profile, ciia_factor=given, ciia_source="given on the command line"
        )
    path = Path(spec.removeprefix("bench:"))
    try:
        variants = {v["name"]: v for v in json.loads(path.read_text())["variants"]}
        factor = variants["+pruning"]["total_ms"] / variants["vanilla"]["total_ms"]
    except (OSError, ValueError, KeyError, TypeError, ZeroDivisionError) as error:
        raise ValueError(
            f"{path}: not a bench edge JSON with 'vanilla' and '+pruning' variants ({error!r})"
        ) from error
    if not factor > 0.0:
        raise ValueError(f"{path}: the +pruning / vanilla time ratio {factor} is not positive")
    return dataclasses.replace(
        profile, ciia_factor=factor, ciia_source=f"measured: +pruning / vanilla total in {path}"
    )
