"""The ground-truth "oracle" segmenter: the evaluation's "model run on every frame".

It answers with the ground-truth instances of the dataset frame a request names (its source_ref
and frame_id), after an optional modelled latency, so that an evaluation can separate what the
system design costs from what the model gets wrong (as the paper does). It is exact by
construction and is not a model: use ``maskrcnn`` for real inference.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence

from edgeis.datasets import FrameSource, open_source
from edgeis.server.segmenters.base import Detection, SegmentationTask, SegmenterError

MAX_OPEN_SOURCES = 64


class OracleSegmenter:
    """Ground truth of the named frame; ``latency_ms`` per batch plus ``per_image_ms`` per frame."""

    name = "oracle"

    def __init__(
        self,
        *,
        class_names: tuple[str, ...],
        latency_ms: float = 0.0,
        per_image_ms: float = 0.0,
    ) -> None:
        if latency_ms < 0 or per_image_ms < 0:
            raise ValueError("oracle latencies must be >= 0 ms")
        self.class_names = class_names
        self._latency_ms = latency_ms
        self._per_image_ms = per_image_ms
        self._sources: dict[str, FrameSource] = {}
        self._opening = threading.Lock()  # guards _sources and _ref_locks
        self._ref_locks: dict[str, threading.Lock] = {}  # refs being opened

    def prepare(self, source_ref: str) -> None:
        """Open ``source_ref`` now (outside the model worker), so ``segment`` finds it ready."""
        if not source_ref:
            raise SegmenterError("the oracle segmenter needs requests that name their source_ref")
        self._source(source_ref)

    def segment(self, tasks: Sequence[SegmentationTask]) -> list[list[Detection]]:
        started = time.perf_counter()
        results = [self._truth_of(task) for task in tasks]
        modelled_s = (self._latency_ms + self._per_image_ms * len(tasks)) / 1e3
        remaining_s = modelled_s - (time.perf_counter() - started)
        if remaining_s > 0:
            time.sleep(remaining_s)
        return results

    def _truth_of(self, task: SegmentationTask) -> list[Detection]:
        if not task.source_ref:
            raise SegmenterError("the oracle segmenter needs requests that name their source_ref")
        source = self._source(task.source_ref)
        if not 0 <= task.frame_id < len(source):
            raise SegmenterError(
                f"frame_id {task.frame_id} outside {task.source_ref!r} (0..{len(source) - 1})"
            )
        frame = source.frame(task.frame_id)
        if frame.truth is None:
            raise SegmenterError(f"source {task.source_ref!r} has no ground truth")
        if frame.image.shape[:2] != task.image.shape[:2]:
            raise SegmenterError(
                f"image is {task.image.shape[1]}x{task.image.shape[0]} but frame {task.frame_id} "
                f"of {task.source_ref!r} is {frame.image.shape[1]}x{frame.image.shape[0]}"
            )
        truth = frame.truth
        return [
            Detection(
                class_id=int(truth.classes[instance_id]), score=1.0, mask=truth.mask(instance_id)
            )
            for instance_id in sorted(truth.classes)
            if truth.mask(instance_id).any()
        ]

    def _source(self, ref: str) -> FrameSource:
        """The open source ``ref``; opened here if it is not yet. prepare() and segment() run in
        different threads: the shared lock guards only the dicts, so opening one source holds
        up the callers of that source alone, never the model worker on another."""
        with self._opening:
            source = self._sources.get(ref)
            if source is not None:
                return source
            ref_lock = self._ref_locks.setdefault(ref, threading.Lock())
        with ref_lock:  # one opening per ref
            with self._opening:
                source = self._sources.get(ref)
            if source is not None:  # opened while this caller waited
                return source
            try:
                source = open_source(ref)
            except (ValueError, FileNotFoundError) as error:
                raise SegmenterError(f"cannot open source_ref {ref!r}: {error}") from error
            finally:
                if source is None:  # failed: the next caller tries again
                    with self._opening:
                        self._ref_locks.pop(ref, None)
            with self._opening:
                if len(self._sources) >= MAX_OPEN_SOURCES:
                    self._sources.pop(next(iter(self._sources)))
                self._sources[ref] = source
                self._ref_locks.pop(ref, None)
            return source
