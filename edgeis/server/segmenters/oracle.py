"""The ground-truth "oracle" segmenter: the evaluation's "model run on every frame".

It answers with the ground-truth instances of the dataset frame a request names (its source_ref
and frame_id), after an optional modelled latency, so that an evaluation can separate what the
system design costs from what the model gets wrong (as the paper does). It is exact by
construction and is not a model: use ``maskrcnn`` for real inference.

Sources are opened by ``prepare`` (the server calls it off the model thread, one opening at a
time); ``segment`` (the model thread) only reads the open ones and refuses a request whose source
is not open, so opening a source never costs model-thread time. The open sources hold at most
``cache_bytes`` of arrays (measured by walking each source's attributes for numpy arrays); past
it the least recently used are closed. Errors name the field and a fixed reason, never the
source's files (the server sends them to the device).

Like the model it stands for, the oracle takes a frame at its captured size or scaled down to
its ``input_sides`` (as a device sends it to a server that says it resizes so), and answers at
the size the task asks for (``truth_masks``): the captured size, or the image's, to which the
truth is scaled.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import OrderedDict
from collections.abc import Sequence

import numpy as np

from edgeis.datasets import FrameSource, GroundTruth, open_source
from edgeis.masks import resized_mask
from edgeis.protocol import input_size
from edgeis.server.segmenters.base import Detection, SegmentationTask, SegmenterError

log = logging.getLogger(__name__)

MAX_OPEN_SOURCES = 64
DEFAULT_CACHE_BYTES = 512 * 1024 * 1024
_FOOTPRINT_DEPTH = 6


def footprint_bytes(root: object) -> int:
    """Bytes of the numpy arrays reachable from ``root`` through attributes, lists, tuples and
    dicts (each array counted once, ``_FOOTPRINT_DEPTH`` levels deep): an open source's memory."""
    seen: set[int] = set()
    total = 0
    stack: list[tuple[object, int]] = [(root, 0)]
    while stack:
        value, depth = stack.pop()
        if id(value) in seen or depth > _FOOTPRINT_DEPTH:
            continue
        seen.add(id(value))
        if isinstance(value, np.ndarray):
            base = value.base if isinstance(value.base, np.ndarray) else value
            if base is value or id(base) not in seen:
                seen.add(id(base))
                total += base.nbytes
        elif isinstance(value, dict):
            stack.extend((item, depth + 1) for item in value.values())
        elif isinstance(value, list | tuple | set | frozenset):
            stack.extend((item, depth + 1) for item in value)
        elif hasattr(value, "__dict__") and not isinstance(value, type):
            stack.extend((item, depth + 1) for item in vars(value).values())
        elif hasattr(value, "__slots__"):
            slots = [getattr(value, name, None) for name in getattr(value, "__slots__", ())]
            stack.extend((item, depth + 1) for item in slots)
    return total


def truth_masks(
    truth: GroundTruth, task: SegmentationTask, sides: tuple[int, int]
) -> list[Detection]:
    """The instances of ``truth`` (of the captured frame) as ``task``'s detections: its image
    is the captured frame or that frame scaled to the input ``sides``, and the masks are drawn
    at its ``mask_shape`` (the captured size, or the image's: each mask area-averaged down,
    ``resized_mask``); SegmenterError for any other size."""
    captured = truth.shape
    h, w = captured
    image = task.image.shape[:2]
    scaled = input_size(w, h, *sides)[::-1]
    if image not in (captured, scaled):
        raise SegmenterError(
            f"image: is {image[1]}x{image[0]}, the source's frame is {w}x{h}"
            + (f" or {scaled[1]}x{scaled[0]} scaled to the model's input" if scaled != captured
               else "")
        )  # fmt: skip
    shape = task.mask_shape
    if shape not in (captured, image):
        raise SegmenterError(
            f"result_width: the result size {shape[1]}x{shape[0]} is neither the source's "
            f"frame ({w}x{h}) nor the image's"
        )
    found = []
    for instance_id in sorted(truth.classes):
        mask = truth.mask(instance_id)
        if not mask.any():
            continue
        found.append(Detection(class_id=int(truth.classes[instance_id]), score=1.0,
                               mask=resized_mask(mask, shape[1], shape[0])))  # fmt: skip
    return found


class OracleSegmenter:
    """Ground truth of the named frame; ``latency_ms`` per batch plus ``per_image_ms`` per frame;
    ``input_sides``: the input resize it says it has (see the module docstring)."""

    name = "oracle"

    def __init__(
        self,
        *,
        class_names: tuple[str, ...],
        latency_ms: float = 0.0,
        per_image_ms: float = 0.0,
        cache_bytes: int = DEFAULT_CACHE_BYTES,
        open_on_segment: bool = True,
        input_sides: tuple[int, int] = (0, 0),
    ) -> None:
        """open_on_segment: let ``segment`` open a source itself (for callers without a
        ``prepare`` step, such as the simulator); the server's oracle has it off."""
        if latency_ms < 0 or per_image_ms < 0:
            raise ValueError("oracle latencies must be >= 0 ms")
        if cache_bytes < 1:
            raise ValueError(f"cache_bytes must be >= 1, got {cache_bytes}")
        self.class_names = class_names
        self.input_sides = input_sides
        self._latency_ms = latency_ms
        self._per_image_ms = per_image_ms
        self._cache_bytes = cache_bytes
        self._open_on_segment = open_on_segment
        self._sources: OrderedDict[str, tuple[FrameSource, int]] = OrderedDict()
        self._lock = threading.Lock()  # guards _sources
        self._opening = threading.Lock()  # one opening at a time

    @property
    def cached_bytes(self) -> int:
        """Bytes of arrays the open sources hold."""
        with self._lock:
            return sum(size for _, size in self._sources.values())

    def is_open(self, source_ref: str) -> bool:
        """Whether ``source_ref`` is open (then ``prepare`` has nothing to do)."""
        with self._lock:
            return source_ref in self._sources

    def prepare(self, source_ref: str) -> None:
        """Open ``source_ref`` now (outside the model worker), so ``segment`` finds it ready."""
        if not source_ref:
            raise SegmenterError("source_ref: the oracle segmenter needs one")
        self._source(source_ref, open_missing=True)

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
            raise SegmenterError("source_ref: the oracle segmenter needs one")
        source = self._source(task.source_ref, open_missing=self._open_on_segment)
        if not 0 <= task.frame_id < len(source):
            raise SegmenterError(f"frame_id: is outside the source (0..{len(source) - 1})")
        frame = source.frame(task.frame_id)
        if frame.truth is None:
            raise SegmenterError("source_ref: has no ground truth")
        return truth_masks(frame.truth, task, self.input_sides)

    def _source(self, ref: str, *, open_missing: bool) -> FrameSource:
        """The open source ``ref``; with ``open_missing`` opened here if it is not yet (one
        opening at a time), else SegmenterError."""
        with self._lock:
            entry = self._sources.get(ref)
            if entry is not None:
                self._sources.move_to_end(ref)
                return entry[0]
        if not open_missing:
            raise SegmenterError("source_ref: is not open on this server")
        with self._opening:
            with self._lock:
                entry = self._sources.get(ref)
            if entry is not None:  # opened while this caller waited
                return entry[0]
            try:
                source = open_source(ref)
            except (ValueError, OSError) as error:
                log.info("source_ref %r cannot be opened: %s", ref[:80], error)
                raise SegmenterError("source_ref: cannot be opened") from None
            size = footprint_bytes(source)
            if size > self._cache_bytes:
                raise SegmenterError("source_ref: is over the server's source memory budget")
            with self._lock:
                self._sources[ref] = (source, size)
                self._evict()
            return source

    def _evict(self) -> None:
        """Close the least recently used sources past the budget (lock held)."""
        total = sum(size for _, size in self._sources.values())
        while len(self._sources) > 1 and (
            total > self._cache_bytes or len(self._sources) > MAX_OPEN_SOURCES
        ):
            _, (_, size) = self._sources.popitem(last=False)
            total -= size
