"""Observers of a ``DevicePipeline``: scoring against ground truth, the per-frame trace, the
overlay and the request log. None of them changes what the device does; a driver attaches
the ones its run asks for."""

from __future__ import annotations

from edgeis.client.overlay import OverlayWriter
from edgeis.client.pipeline import FrameShown, PipelineObserver, ResultApplied
from edgeis.client.report import ClientRecorder
from edgeis.client.trace import FrameTrace
from edgeis.scoring import FrameScore, Prediction, match_instances


class Scoring(PipelineObserver):
    """Scores each shown frame that carries ground truth and adds it to ``recorder``'s
    accuracy; ``last`` is the latest frame's score (None without ground truth)."""

    def __init__(self, recorder: ClientRecorder) -> None:
        self.recorder = recorder
        self.last: FrameScore | None = None

    def frame_shown(self, event: FrameShown) -> None:
        step = event.step
        self.last = None
        if step.frame.truth is None:
            return
        predictions = [Prediction(class_id=m.class_id, mask=m.mask) for m in step.shown]
        self.last = match_instances(predictions, step.frame.truth)
        self.recorder.scored(self.last, has_result=event.has_result)


class TraceObserver(PipelineObserver):
    """Writes the per-frame trace (``edgeis.client.trace``); each frame's object scores come
    from ``scoring``, which must be attached before this observer."""

    def __init__(self, trace: FrameTrace, scoring: Scoring) -> None:
        self.trace = trace
        self.scoring = scoring

    def frame_shown(self, event: FrameShown) -> None:
        step = event.step
        self.trace.frame(
            step.frame.index, capture_s=event.capture_s, device_ms=step.device_ms,
            mask_age_ms=event.mask_age_ms, shown=step.shown, score=self.scoring.last,
        )  # fmt: skip

    def result_applied(self, event: ResultApplied) -> None:
        self.trace.result(
            event.frame_index, after_frame=event.after_frame, instances=event.instances
        )


class OverlayObserver(PipelineObserver):
    """Hands each shown frame and its masks to ``writer``, which draws and writes them in its
    own thread (a full queue drops the overlay frame, never delays the device)."""

    def __init__(self, writer: OverlayWriter) -> None:
        self.writer = writer

    def frame_shown(self, event: FrameShown) -> None:
        if not self.writer.active:
            return
        step = event.step
        self.writer.submit(
            step.frame.index, step.frame.image, step.shown, capture_s=event.capture_s,
            mask_age_ms=event.mask_age_ms,
        )  # fmt: skip
