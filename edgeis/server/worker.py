"""What the batcher runs in the model worker thread: one batch, measured, each request isolated."""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence

from edgeis.protocol import InferRequest, StatusCode
from edgeis.server.inference import (
    BatchInference,
    DecodedRequest,
    InferenceResult,
    RequestFailed,
    request_of,
)
from edgeis.server.isolation import run_isolated
from edgeis.server.metrics import ServerMetrics

log = logging.getLogger(__name__)


class WorkerBatch:
    """The batch runner, measured, with each request isolated (runs in the worker thread).

    A decoder or model error that escapes ``BatchInference`` (e.g. ``cv2.error`` from an image
    whose header claims a billion pixels) would fail every request of the batch; then each
    request runs alone, and only the one that fails alone is answered INTERNAL.
    """

    def __init__(self, run: BatchInference, metrics: ServerMetrics) -> None:
        self._run = run
        self._metrics = metrics

    def __call__(
        self, requests: Sequence[InferRequest | DecodedRequest]
    ) -> list[InferenceResult | RequestFailed]:
        started = time.perf_counter()

        def batch_failed(error: Exception) -> None:
            log.warning(
                "a batch of %d failed (%s: %s); running its requests one by one",
                len(requests), type(error).__name__, error,
            )  # fmt: skip

        try:
            return run_isolated(
                self._run,
                requests,
                errors=Exception,  # whatever escapes: the request that fails alone is logged
                failed_alone=_failed_alone,
                batch_failed=batch_failed,
            )
        finally:
            self._metrics.batch_size.observe(len(requests))
            self._metrics.model.observe(time.perf_counter() - started)


def _failed_alone(item: InferRequest | DecodedRequest, _: Exception) -> RequestFailed:
    """A request's own failure, answered to it alone (the log says what)."""
    request = request_of(item)
    log.exception("frame %d of %s failed in the worker", request.frame_id, request.client_id)
    return RequestFailed(StatusCode.INTERNAL, "request: failed inside the server")
