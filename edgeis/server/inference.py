"""One batch of inference requests, run in the model worker thread: decode, segment, contour.

Each request fails alone: a frame that does not decode, or that the segmenter rejects, gets its
own error while the rest of the batch is answered. The server decodes frames before they reach the
model worker (``decodepool``) and hands them in as ``DecodedRequest``; a plain ``InferRequest`` is
decoded here (the simulator's path).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from edgeis.encoding.decoders import decode_image
from edgeis.encoding.errors import CodecError
from edgeis.masks import mask_to_wire
from edgeis.protocol import InferReply, InferRequest, Instance, ServerTimings, StatusCode
from edgeis.protocol.limits import MAX_INSTANCES
from edgeis.server.isolation import run_isolated
from edgeis.server.search import FullSearchPolicy
from edgeis.server.segmenters import Detection, SegmentationTask, Segmenter, SegmenterError


class RequestFailed(Exception):
    """A request could not be served; ``status`` and the message go back to the client."""

    def __init__(self, status: StatusCode, detail: str) -> None:
        super().__init__(detail)
        self.status = status
        self.detail = detail


@dataclass(frozen=True)
class DecodedRequest:
    """A request whose frame is decoded: (H, W, 3) uint8 BGR ``image``, its decode time, ms."""

    request: InferRequest
    image: np.ndarray
    decode_ms: float


def request_of(item: InferRequest | DecodedRequest) -> InferRequest:
    """The request of a batch item."""
    return item.request if isinstance(item, DecodedRequest) else item


@dataclass(frozen=True)
class InferenceResult:
    """Instances found in one frame and the worker-side timings (ms); full_search: why the whole
    frame was searched although the request named regions (``edgeis.server.search``), None when
    the model searched its regions only or had no policy to ask."""

    instances: tuple[Instance, ...]
    decode_ms: float
    model_ms: float
    encode_ms: float
    full_search: str | None = None


def infer_reply(
    request: InferRequest,
    result: InferenceResult,
    *,
    server_id: str,
    queued_ms: float = 0.0,
    batch_size: int = 1,
) -> InferReply:
    """The reply to ``request`` served as ``result`` by ``server_id``, after ``queued_ms`` in the
    queue, in a batch of ``batch_size``: what the live server and the simulated edge send."""
    return InferReply(
        frame_id=request.frame_id,
        server_id=server_id,
        instances=result.instances,
        timings=ServerTimings(
            queued_ms=queued_ms,
            decode_ms=result.decode_ms,
            model_ms=result.model_ms,
            encode_ms=result.encode_ms,
            batch_size=batch_size,
        ),
    )


class BatchInference:
    """Callable run by the Batcher: ``(requests) -> [InferenceResult | RequestFailed, ...]``.

    With a ``full_search`` policy, a request it picks reaches the segmenter without its priors
    and new-content boxes, so an accelerated model searches the whole frame."""

    def __init__(
        self,
        segmenter: Segmenter,
        *,
        contour_epsilon_px: float,
        full_search: FullSearchPolicy | None = None,
    ) -> None:
        self._segmenter = segmenter
        self._epsilon = contour_epsilon_px
        self._full_search = full_search

    def __call__(
        self, requests: Sequence[InferRequest | DecodedRequest]
    ) -> list[InferenceResult | RequestFailed]:
        outcomes: list[InferenceResult | RequestFailed | None] = [None] * len(requests)
        tasks: dict[int, SegmentationTask] = {}
        decode_ms: dict[int, float] = {}
        full_search: dict[int, str | None] = {}
        for index, item in enumerate(requests):
            request = request_of(item)
            if isinstance(item, DecodedRequest):
                image, decode_ms[index] = item.image, item.decode_ms
            else:
                started = time.perf_counter()
                try:
                    image = decode_image(request.image)
                except CodecError:
                    outcomes[index] = RequestFailed(
                        StatusCode.INVALID_ARGUMENT, "image: cannot be decoded"
                    )
                    continue
                decode_ms[index] = (time.perf_counter() - started) * 1e3
            why = full_search[index] = (
                None if self._full_search is None else self._full_search.reason(request)
            )
            tasks[index] = SegmentationTask(
                image=image,
                frame_id=request.frame_id,
                source_ref=request.source_ref,
                priors=request.priors if why is None else (),
                new_content_boxes=request.new_content_boxes if why is None else (),
                result_size=(
                    (request.result_height, request.result_width) if request.result_width else None
                ),
            )
        started = time.perf_counter()
        detections = self._segment(tasks)
        model_ms = (time.perf_counter() - started) * 1e3
        for index, found in detections.items():
            if isinstance(found, RequestFailed):
                outcomes[index] = found
                continue
            started = time.perf_counter()
            strongest = sorted(found, key=lambda d: d.score, reverse=True)[:MAX_INSTANCES]
            instances = tuple(self._instance(d) for d in strongest)
            outcomes[index] = InferenceResult(
                instances=tuple(i for i in instances if i is not None),
                decode_ms=decode_ms[index],
                model_ms=model_ms,
                encode_ms=(time.perf_counter() - started) * 1e3,
                full_search=full_search[index],
            )
        assert all(outcome is not None for outcome in outcomes)
        return outcomes  # type: ignore[return-value]

    def _segment(
        self, tasks: dict[int, SegmentationTask]
    ) -> dict[int, list[Detection] | RequestFailed]:
        if not tasks:
            return {}
        # A bad task fails the segmenter's batch; then each runs alone, so only that one fails.
        results = run_isolated(
            self._segmenter.segment,
            list(tasks.values()),
            errors=SegmenterError,
            failed_alone=lambda _, error: RequestFailed(StatusCode.INVALID_ARGUMENT, str(error)),
        )
        return dict(zip(tasks, results, strict=True))

    def _instance(self, detection: Detection) -> Instance | None:
        wire = mask_to_wire(detection.mask, self._epsilon)
        if wire is None:
            return None
        box, rings = wire
        return Instance(class_id=detection.class_id, score=detection.score, box=box, rings=rings)
