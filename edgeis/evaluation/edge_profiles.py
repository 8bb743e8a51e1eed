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

Systems with the paper's contour-instructed inference acceleration (CIIA) run at
``CIIA_LATENCY_FACTOR`` of the profile: the paper's Fig. 14 reports that the acceleration
"reduces the latency by 48%" (Sec. VI-E-2).
"""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass

CIIA_LATENCY_FACTOR = 0.52


@dataclass(frozen=True, kw_only=True)
class EdgeProfile:
    """An edge node: ``model_ms`` per frame (batches of one), and where the figure comes from."""

    name: str
    model_ms: float
    source: str

    def latency_ms(self, *, accelerated: bool) -> float:
        """Model time of one frame, ms, with or without CIIA."""
        return self.model_ms * (CIIA_LATENCY_FACTOR if accelerated else 1.0)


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
