"""What an Infer request goes through before the model's queue: checks, budget, source, decode.

``FrameIntake.take`` refuses an image over the size limits, one whose own header disagrees with
its declaration or that would cost too much to decode (``imageguard``), and one over its
identity's decode budget (``admission``); has the segmenter open the request's ``source_ref``
when it is allowed (``allowed_source_refs``), in a thread of its own with at most
``MAX_WAITING_OPENS`` openings waiting, so an opening never runs on the model thread or the event
loop; then decodes the image in the decode pool (``decodepool``). What it returns is ready for
the model worker. Refusals are ``RequestFailed`` with a fixed detail (``admission.Reason``).
"""

from __future__ import annotations

import asyncio
import time
from concurrent.futures import ThreadPoolExecutor

from edgeis.encoding.errors import CodecError
from edgeis.protocol import InferRequest, StatusCode
from edgeis.server.admission import Admission, Reason, refusal
from edgeis.server.config import ServerConfig
from edgeis.server.decodepool import DecodePool, DecodeRefused
from edgeis.server.imageguard import ImageHeaderError, ImageTooCostly, check_image_header
from edgeis.server.inference import DecodedRequest, RequestFailed
from edgeis.server.metrics import ServerMetrics
from edgeis.server.segmenters import Segmenter, SegmenterError

MAX_WAITING_OPENS = 4
"""Source openings waiting for the opener thread; beyond them a request is refused at once."""


class FrameIntake:
    """Checks, opens the source of and decodes an Infer request's frame (see the module)."""

    def __init__(
        self,
        config: ServerConfig,
        segmenter: Segmenter,
        admission: Admission,
        metrics: ServerMetrics,
    ) -> None:
        self.config = config
        self.segmenter = segmenter
        self.admission = admission
        self.metrics = metrics
        self.decoder = DecodePool(
            workers=config.decode_workers,
            max_waiting=config.decode_queue,
            deadline_ms=config.decode_deadline_ms,
        )
        self._opener = ThreadPoolExecutor(max_workers=1, thread_name_prefix="source")
        self._opens_waiting = 0

    async def take(self, request: InferRequest, identity: str, deadline: float) -> DecodedRequest:
        """``request`` checked, its source open and its frame decoded, by ``deadline``
        (``time.monotonic()`` s); RequestFailed otherwise."""
        image = request.image
        limits = self.config.max_image_width, self.config.max_image_height
        if image.width > limits[0] or image.height > limits[1]:
            raise RequestFailed(
                StatusCode.INVALID_ARGUMENT,
                f"image is {image.width}x{image.height}, the limit is {limits[0]}x{limits[1]}",
            )
        result_w, result_h = request.result_size()  # the masks drawn cost as an image that big
        if result_w > limits[0] or result_h > limits[1]:
            raise RequestFailed(
                StatusCode.INVALID_ARGUMENT,
                f"result size is {result_w}x{result_h}, the limit is {limits[0]}x{limits[1]}",
            )
        try:
            cost_px = check_image_header(image)
        except ImageTooCostly:
            self.metrics.decode_refused.inc(reason="too_costly")
            detail = refusal("image", Reason.TOO_COSTLY)
            raise RequestFailed(StatusCode.INVALID_ARGUMENT, detail) from None
        except ImageHeaderError as error:
            raise RequestFailed(StatusCode.INVALID_ARGUMENT, f"image: {error}") from None
        try:
            self.admission.charge_decode(identity, cost_px)
        except RequestFailed:
            self.metrics.decode_refused.inc(reason="budget")
            raise
        await self._prepare_source(request.source_ref, deadline)
        return await self._decode(request, deadline)

    async def _decode(self, request: InferRequest, deadline: float) -> DecodedRequest:
        try:
            decoded = await self.decoder.decode(request.image, deadline)
        except DecodeRefused as error:
            self.metrics.decode_refused.inc(reason=error.reason)
            reason = Reason.BUSY if error.reason == "busy" else Reason.TOO_COSTLY
            raise RequestFailed(StatusCode.RESOURCE_EXHAUSTED, refusal("image", reason)) from None
        except CodecError:
            detail = refusal("image", Reason.UNDECODABLE)
            raise RequestFailed(StatusCode.INVALID_ARGUMENT, detail) from None
        return DecodedRequest(request, decoded.image, decoded.decode_ms)

    async def _prepare_source(self, ref: str, deadline: float) -> None:
        """Refuse a ``source_ref`` not allowed here; have the segmenter open an allowed one.
        A segmenter without the ``prepare`` hook opens no source: its requests' refs are not
        looked at (a device names its source whatever the server runs)."""
        prepare = getattr(self.segmenter, "prepare", None)  # optional hook, see Segmenter
        if not ref or prepare is None:
            return
        allowed = self.config.allowed_source_refs
        # A prefix is a path for folder and file sources: ".." would climb out of it.
        if not any(ref.startswith(prefix) for prefix in allowed) or ".." in ref:
            raise RequestFailed(
                StatusCode.INVALID_ARGUMENT, refusal("source_ref", Reason.NOT_SERVED)
            )
        is_open = getattr(self.segmenter, "is_open", None)
        if is_open is not None and is_open(ref):
            return
        if self._opens_waiting >= MAX_WAITING_OPENS:
            raise RequestFailed(StatusCode.RESOURCE_EXHAUSTED, refusal("source_ref", Reason.BUSY))
        loop = asyncio.get_running_loop()
        self._opens_waiting += 1
        opening = self._opener.submit(prepare, ref)  # counted until it ends, even if abandoned
        opening.add_done_callback(lambda _: loop.call_soon_threadsafe(self._opened))
        try:
            await asyncio.wait_for(
                asyncio.wrap_future(opening), max(0.0, deadline - time.monotonic())
            )
        except SegmenterError as error:
            raise RequestFailed(StatusCode.INVALID_ARGUMENT, str(error)) from None
        except TimeoutError:
            raise RequestFailed(
                StatusCode.DEADLINE_EXCEEDED, refusal("source_ref", Reason.DEADLINE)
            ) from None

    def _opened(self) -> None:
        self._opens_waiting -= 1

    def close(self) -> None:
        """Stop decoding and opening; what runs ends on its own."""
        self.decoder.close()
        self._opener.shutdown(wait=False, cancel_futures=True)
