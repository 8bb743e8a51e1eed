"""The model on the device itself: the ``mobile-only`` system (paper VI-B, "pure mobile").

Instead of offloading, the device runs the segmenter in its own worker thread, so the device is
busy for the whole model time and the camera frames that arrive meanwhile are dropped, exactly as
a phone running Mask R-CNN would drop them. There is no network: the masks go straight to the
tracker, with no contours in between. The segmenter is one of the server's
(``edgeis.server.segmenters``): ``maskrcnn`` with real weights runs the real model on this CPU;
``oracle`` answers the ground truth after a modelled per-frame latency, to stand in for a phone
whose model time is known (e.g. from a published figure) while the accuracy of the model itself
is kept the same as the edge's.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from edgeis.datasets import Frame
from edgeis.protocol import Prior
from edgeis.protocol.limits import MAX_INSTANCES
from edgeis.server.config import SegmenterConfig
from edgeis.server.segmenters import Detection, SegmentationTask, Segmenter, build_segmenter


@dataclass(frozen=True)
class OnDeviceResult:
    """What one on-device model run found: detections and the run's duration (ms)."""

    detections: list[Detection]
    model_ms: float

    @property
    def found(self) -> list[tuple[int, float, np.ndarray]]:
        """(class id, score, (H, W) bool mask) of the detections, as many as a reply may carry
        (``MAX_INSTANCES``): what ``DeviceClient.accept_masks`` takes."""
        return [(d.class_id, d.score, d.mask) for d in self.detections[:MAX_INSTANCES]]


class OnDeviceModel:
    """Runs ``config``'s segmenter on the device's frames (call from the device thread only)."""

    def __init__(self, config: SegmenterConfig, *, source_ref: str) -> None:
        """source_ref: the dataset reference of the device's source (the oracle reads its
        ground truth; a real model ignores it)."""
        self.config = config
        self._segmenter: Segmenter = build_segmenter(config)
        self._source_ref = source_ref
        prepare = getattr(self._segmenter, "prepare", None)  # optional hook, see Segmenter
        if prepare is not None and source_ref:
            prepare(source_ref)

    @property
    def class_names(self) -> tuple[str, ...]:
        return self._segmenter.class_names

    def segment(self, frame: Frame, priors: tuple[Prior, ...] = ()) -> OnDeviceResult:
        """Detections on ``frame`` (image (H, W, 3) uint8 BGR) and the model time, ms."""
        started = time.perf_counter()
        task = SegmentationTask(
            image=frame.image, frame_id=frame.index, source_ref=self._source_ref, priors=priors
        )
        (detections,) = self._segmenter.segment([task])
        return OnDeviceResult(detections, (time.perf_counter() - started) * 1e3)
