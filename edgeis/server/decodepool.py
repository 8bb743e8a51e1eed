"""Image decoding off the model thread, in a bounded pool with a deadline per image.

A request's image is decoded here, before it reaches the batcher, so the model worker only ever
runs the model: an image that is slow to decode delays the requests behind it in this pool, never
a batch. The pool runs ``workers`` decodes at once and keeps at most ``max_waiting`` more queued;
beyond that a request is refused at once (``DecodeRefused``, RESOURCE_EXHAUSTED). Each decode has
a deadline (``deadline_ms``, or the request's own if sooner): past it the request is answered
and the decode abandoned: its thread finishes on its own (a C decoder cannot be interrupted) and
its result is dropped. An abandoned decode still holds its place in the pool until it ends, so
hostile images can fill the pool, never grow it; the header checks of ``imageguard`` (run before)
bound what any one decode can cost.

OpenCV, libwebp and PyAV release the GIL while they decode, so the pool's threads run beside the
event loop and the model thread.
"""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from edgeis.encoding.decoders import decode_image
from edgeis.protocol import ImagePayload


class DecodeRefused(Exception):
    """The image was not decoded: the pool is full, or its decode outlasted its deadline.

    reason: "busy" or "deadline".
    """

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class Decoded:
    """A decoded frame: (H, W, 3) uint8 BGR ``image`` and the time its decode took, ms."""

    image: np.ndarray
    decode_ms: float


class DecodePool:
    """``await pool.decode(payload, deadline)``: the decoded image, from a bounded thread pool.

    workers: decodes run at once (threads). max_waiting: decodes queued behind them.
    deadline_ms: the longest one decode may take before it is abandoned.
    decoder: ``(payload) -> (H, W, 3) uint8`` (``edgeis.encoding.decoders.decode_image``;
        raises CodecError).
    """

    def __init__(
        self,
        *,
        workers: int,
        max_waiting: int,
        deadline_ms: float,
        decoder: Callable[[ImagePayload], np.ndarray] = decode_image,
    ) -> None:
        if workers < 1 or max_waiting < 0 or deadline_ms <= 0:
            raise ValueError("workers must be >= 1, max_waiting >= 0 and deadline_ms > 0")
        self.workers = workers
        self.max_waiting = max_waiting
        self.deadline_ms = deadline_ms
        self._decoder = decoder
        self._executor = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="decode")
        self._lock = threading.Lock()
        self._held = 0  # decodes submitted and not finished, abandoned ones included
        self.abandoned = 0  # decodes whose requests were answered before they ended

    @property
    def held(self) -> int:
        """Decodes running or queued (those abandoned but still running included)."""
        return self._held

    async def decode(self, payload: ImagePayload, deadline: float) -> Decoded:
        """Decode ``payload`` by ``deadline`` (``time.monotonic()`` s) or ``deadline_ms`` from
        now, whichever is sooner. Raises DecodeRefused, or CodecError for an undecodable image."""
        with self._lock:
            if self._held >= self.workers + self.max_waiting:
                raise DecodeRefused("busy", f"{self._held} images are being decoded")
            self._held += 1
        try:
            future = self._executor.submit(self._timed, payload)
        except RuntimeError:  # shut down
            self._finished(None)
            raise DecodeRefused("busy", "the decoder is shutting down") from None
        future.add_done_callback(self._finished)
        timeout_s = min(self.deadline_ms / 1e3, max(0.0, deadline - time.monotonic()))
        try:
            return await asyncio.wait_for(asyncio.wrap_future(future), timeout_s)
        except TimeoutError:
            if not future.cancel():  # running: it ends on its own, its result dropped
                with self._lock:
                    self.abandoned += 1
            raise DecodeRefused(
                "deadline", f"decoding took longer than {timeout_s * 1e3:.0f} ms"
            ) from None

    def _timed(self, payload: ImagePayload) -> Decoded:
        started = time.perf_counter()
        image = self._decoder(payload)
        return Decoded(image, (time.perf_counter() - started) * 1e3)

    def _finished(self, _: Future[Decoded] | None) -> None:
        with self._lock:
            self._held -= 1

    def close(self) -> None:
        """Stop taking decodes; running ones end on their own (not waited for)."""
        self._executor.shutdown(wait=False, cancel_futures=True)
