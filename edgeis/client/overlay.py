"""Overlay output: masks, labels and a HUD drawn on frames, written as H.264 MP4 or PNGs.

``draw_overlay`` tints each shown mask, outlines it and labels it with its class and the method
that carried it to this frame ("edge", "vo", "flow", ...) on a filled background; a HUD bar at
the top gives the frame number, the device's frame rate, the age of the newest mask and the
link. ``OverlayWriter`` draws and encodes in its own thread, fed by a bounded queue: when the
writer falls behind, overlay frames are dropped (counted in ``dropped``); the device's own
frames never wait for it. The MP4 is H.264 (libx264 through PyAV, yuv420p, so browsers play
it) and each frame is stamped with its capture time (ms), so it plays at the speed of the run
even though the device processes fewer frames than the camera delivers.
"""

from __future__ import annotations

import logging
import queue
import threading
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import av
import cv2
import numpy as np

from edgeis.client.interfaces import TrackedMask

log = logging.getLogger(__name__)

_PALETTE = np.array(
    [
        (230, 25, 75),
        (60, 180, 75),
        (255, 225, 25),
        (0, 130, 200),
        (245, 130, 48),
        (145, 30, 180),
        (70, 240, 240),
        (240, 50, 230),
        (210, 245, 60),
        (250, 190, 190),
    ],
    dtype=np.uint8,
)
_FONT = cv2.FONT_HERSHEY_SIMPLEX
TIME_BASE = Fraction(1, 1000)
"""Time base of the MP4's timestamps: milliseconds of capture time."""
QUEUE_FRAMES = 16
"""Overlay frames that may wait for the writer thread before new ones are dropped."""


@dataclass(frozen=True)
class Hud:
    """What the HUD bar shows: frame number, frames processed per second, age of the newest
    mask shown (ms; None: no mask yet) and the link ("lte to edge-0")."""

    frame: int
    fps: float
    mask_age_ms: float | None
    link: str

    def text(self) -> str:
        age = "-" if self.mask_age_ms is None else f"{self.mask_age_ms:.0f} ms"
        parts = [f"frame {self.frame}", f"{self.fps:.1f} fps", f"mask age {age}"]
        if self.link:
            parts.append(f"link {self.link}")
        return "   ".join(parts)


def _text_color(background: np.ndarray) -> tuple[int, int, int]:
    """Black on light backgrounds, white on dark ones (BGR)."""
    b, g, r = (int(c) for c in background)
    return (0, 0, 0) if 0.114 * b + 0.587 * g + 0.299 * r > 150 else (255, 255, 255)


def _label(
    out: np.ndarray, text: str, x: int, y: int, color: np.ndarray, scale: float,
    taken: list[tuple[int, int, int, int]],
) -> None:  # fmt: skip
    """``text`` in a filled box of ``color`` near (x, y), kept inside the image and moved down
    past the boxes in ``taken`` (x0, y0, x1, y1) it would cover; its own box is added there."""
    thickness = max(1, round(scale * 2))
    (tw, th), base = cv2.getTextSize(text, _FONT, scale, thickness)
    pad = max(2, round(4 * scale))
    height, width = out.shape[:2]
    w, h = tw + 2 * pad, th + base + 2 * pad
    x = int(np.clip(x, 0, max(0, width - w)))
    y = int(np.clip(y, 0, max(0, height - h)))
    for _ in range(len(taken)):
        hit = next((t for t in taken if x < t[2] and t[0] < x + w and y < t[3] and t[1] < y + h),
                   None)  # fmt: skip
        if hit is None:
            break
        y = min(hit[3] + 1, max(0, height - h))
    taken.append((x, y, x + w, y + h))
    box_color = tuple(int(c) for c in color)
    cv2.rectangle(out, (x, y), (x + w, y + h), box_color, cv2.FILLED)
    cv2.putText(out, text, (x + pad, y + pad + th), _FONT, scale, _text_color(color), thickness,
                cv2.LINE_AA)  # fmt: skip


def draw_overlay(
    image: np.ndarray,
    masks: Sequence[TrackedMask],
    class_names: Sequence[str],
    hud: Hud | None = None,
) -> np.ndarray:
    """A copy of ``image`` ((H, W, 3) uint8 BGR) with each mask tinted and outlined, one label
    per object (class and transfer method, on the object's colour), and the HUD bar."""
    out = image.copy()
    scale = max(0.45, image.shape[0] / 900)
    for tracked in masks:
        color = _PALETTE[tracked.instance_id % len(_PALETTE)]
        region = tracked.mask
        out[region] = (0.55 * out[region] + 0.45 * color).astype(np.uint8)
        contours, _ = cv2.findContours(
            region.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE
        )
        cv2.drawContours(out, contours, -1, tuple(int(c) for c in color), 2)
    bar = max(22, round(34 * scale)) if hud is not None else 0
    taken = [(0, 0, out.shape[1], bar)] if bar else []  # labels stay below the HUD bar
    for tracked in masks:  # labels after every tint, so no mask covers another's label
        ys, xs = np.nonzero(tracked.mask)
        if not len(xs):
            continue
        color = _PALETTE[tracked.instance_id % len(_PALETTE)]
        known = 0 <= tracked.class_id < len(class_names)
        name = class_names[tracked.class_id] if known else f"class {tracked.class_id}"
        top = int(ys.min())
        left = int(xs[ys == top].min())  # the label sits on the object's topmost point
        _label(out, f"{name} | {tracked.method}", left, top - 24, color, scale, taken)
    if hud is not None:
        out[:bar] = (0.35 * out[:bar]).astype(np.uint8)
        cv2.putText(out, hud.text(), (8, bar - round(9 * scale)), _FONT, scale, (255, 255, 255),
                    max(1, round(scale * 2)), cv2.LINE_AA)  # fmt: skip
    return out


@dataclass(frozen=True)
class _Job:
    index: int
    capture_s: float
    image: np.ndarray
    masks: Sequence[TrackedMask] | None  # None: ``image`` is already drawn
    hud: Hud | None


class OverlayWriter:
    """Writes overlay frames to an H.264 MP4 and/or numbered PNGs, from a thread of its own.

    ``submit`` (the device's call) only appends to a bounded queue; when it is full the overlay
    frame is dropped and counted in ``dropped``. ``close`` drains the queue, finishes the files
    and raises an error the writer thread met (OSError for a file it could not write).
    ``link`` is shown in the HUD and may be changed while running (the server chosen).
    """

    def __init__(
        self,
        *,
        video_path: Path | None,
        png_dir: Path | None,
        fps: float,
        class_names: Sequence[str] = (),
        link: str = "",
        queue_frames: int = QUEUE_FRAMES,
    ) -> None:
        self._video_path = video_path
        self._png_dir = png_dir
        self._fps = fps
        self.class_names = tuple(class_names)
        self.link = link
        self.dropped = 0
        self.written = 0
        self._recent: deque[float] = deque()  # capture times (s) of the last second's frames
        self._queue: queue.Queue[_Job | None] = queue.Queue(maxsize=queue_frames)
        self._error: BaseException | None = None
        self._container: av.container.OutputContainer | None = None
        self._stream: av.video.stream.VideoStream | None = None
        self._last_pts = -1
        self._thread: threading.Thread | None = None
        if png_dir is not None:
            png_dir.mkdir(parents=True, exist_ok=True)
        if video_path is not None:
            video_path.parent.mkdir(parents=True, exist_ok=True)
        if self.active:
            self._thread = threading.Thread(target=self._work, name="overlay", daemon=True)
            self._thread.start()

    @property
    def active(self) -> bool:
        """Whether any output was asked for (drawing can be skipped otherwise)."""
        return self._video_path is not None or self._png_dir is not None

    def submit(
        self,
        index: int,
        image: np.ndarray,
        masks: Sequence[TrackedMask],
        *,
        capture_s: float,
        mask_age_ms: float | None,
    ) -> bool:
        """Queue camera frame ``index`` ((H, W, 3) uint8 BGR, not modified afterwards) with its
        shown masks, captured ``capture_s`` s after the run's start, to be drawn and written.
        False when it was dropped (the writer is behind, or failed)."""
        self._recent.append(capture_s)
        while self._recent and self._recent[0] <= capture_s - 1.0:
            self._recent.popleft()
        hud = Hud(frame=index, fps=float(len(self._recent)), mask_age_ms=mask_age_ms,
                  link=self.link)  # fmt: skip
        return self._put(_Job(index, capture_s, image, tuple(masks), hud))

    def write(self, index: int, frame: np.ndarray, *, capture_s: float | None = None) -> bool:
        """Queue an overlay already drawn ((H, W, 3) uint8 BGR) of camera frame ``index``,
        captured at ``capture_s`` (default: ``index / fps``); False when it was dropped."""
        when = index / self._fps if capture_s is None else capture_s
        return self._put(_Job(index, when, frame, None, None))

    def _put(self, job: _Job) -> bool:
        if not self.active or self._error is not None:
            return False
        try:
            self._queue.put_nowait(job)
        except queue.Full:
            self.dropped += 1
            return False
        return True

    def _work(self) -> None:
        while (job := self._queue.get()) is not None:
            if self._error is not None:
                continue  # drain: close() reports the error
            try:
                self._write(job)
            except (OSError, av.FFmpegError, ValueError) as error:
                self._error = error
                log.error("overlay output stopped: %s", error)

    def _write(self, job: _Job) -> None:
        frame = (
            job.image
            if job.masks is None
            else draw_overlay(job.image, job.masks, self.class_names, job.hud)
        )
        if self._video_path is not None:
            self._encode(frame, job.capture_s)
        if self._png_dir is not None:
            path = self._png_dir / f"{job.index:06d}.png"
            if not cv2.imwrite(str(path), frame):
                raise OSError(f"cannot write {path}")
        self.written += 1

    def _encode(self, frame: np.ndarray, capture_s: float) -> None:
        pts = round(capture_s / TIME_BASE)
        if pts <= self._last_pts:  # two frames in one millisecond: keep the first
            return
        if self._stream is None:
            self._open(frame.shape[1], frame.shape[0])
        assert self._container is not None and self._stream is not None
        height, width = self._stream.height, self._stream.width
        video_frame = av.VideoFrame.from_ndarray(
            np.ascontiguousarray(frame[:height, :width]), format="bgr24"
        ).reformat(format="yuv420p")
        video_frame.pts = pts
        video_frame.time_base = TIME_BASE
        self._container.mux(self._stream.encode(video_frame))
        self._last_pts = pts

    def _open(self, width: int, height: int) -> None:
        assert self._video_path is not None
        try:
            container = av.open(str(self._video_path), mode="w", options={"movflags": "+faststart"})
        except av.FFmpegError as error:
            raise OSError(f"cannot open {self._video_path} for writing: {error}") from error
        stream = container.add_stream("libx264", rate=round(self._fps))
        stream.width, stream.height = width - width % 2, height - height % 2  # yuv420p: even
        stream.pix_fmt = "yuv420p"
        stream.time_base = TIME_BASE
        stream.codec_context.time_base = TIME_BASE
        # no B-frames: decode order is display order, so the file's duration is the last
        # frame's capture time plus one frame, and no frame waits in the encoder for later ones
        stream.options = {"preset": "veryfast", "crf": "23", "bf": "0"}
        self._container, self._stream = container, stream

    def close(self) -> None:
        """Write what is queued, finish the files; raise the writer thread's error if any."""
        if self._thread is not None:
            self._queue.put(None)
            self._thread.join()
            self._thread = None
        if self._container is not None and self._stream is not None:
            try:
                if self._error is None:
                    self._container.mux(self._stream.encode(None))
            finally:
                self._container.close()
                self._container = self._stream = None
        if self.dropped:
            log.info("overlay: %d frames written, %d dropped (the writer was behind)",
                     self.written, self.dropped)  # fmt: skip
        error, self._error = self._error, None
        if error is not None:
            raise error if isinstance(error, OSError) else OSError(f"overlay output: {error}")
