"""``edgeis-client --trace PATH``: one JSON line per processed frame and per edge result.

What the report sums up, frame by frame, for finding where accuracy goes (start-up before the
first result, objects no result has seen yet, a transfer method that fails on some object):

* ``{"event": "frame", "index": int, "capture_s": float, "device_ms": float,
  "mask_age_ms": float | null, "objects": [{"truth": int, "iou": float, "instance": int | null,
  "method": str | null}, ...], "false_positives": int}``: each scored ground-truth object with
  its IoU and the shown mask it matched (its instance id and the method that carried it; null
  when none did); ``objects`` is empty for sources without ground truth;
* ``{"event": "result", "frame": int, "after_frame": int, "instances": int}``: an edge (or
  on-device) result for frame ``frame`` was handed to the tracker after frame ``after_frame``
  was processed (-1: before any).

Written from the device thread only, line-buffered, so a run that is cut short keeps its lines.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from edgeis.client.tracker import TrackedMask
from edgeis.evaluation.metrics import FrameScore


class FrameTrace:
    """The trace file of one device run (see the module docstring)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._file = path.open("w", encoding="utf-8", buffering=1)

    def frame(
        self, index: int, *, capture_s: float, device_ms: float, mask_age_ms: float | None,
        shown: Sequence[TrackedMask], score: FrameScore | None,
    ) -> None:  # fmt: skip
        """One processed frame: what was shown and how each ground-truth object scored."""
        objects = []
        if score is not None:
            for truth_id, iou in sorted(score.ious.items()):
                match = score.matches.get(truth_id)
                mask = shown[match] if match is not None else None
                objects.append(
                    {
                        "truth": truth_id,
                        "iou": round(float(iou), 4),
                        "instance": None if mask is None else mask.instance_id,
                        "method": None if mask is None else mask.method,
                    }
                )
        self._write(
            {
                "event": "frame",
                "index": index,
                "capture_s": round(capture_s, 4),
                "device_ms": round(device_ms, 3),
                "mask_age_ms": None if mask_age_ms is None else round(mask_age_ms, 1),
                "objects": objects,
                "false_positives": 0 if score is None else score.false_positives,
            }
        )

    def result(self, frame: int, *, after_frame: int, instances: int) -> None:
        """An edge result for ``frame`` reached the tracker after ``after_frame``."""
        self._write(
            {"event": "result", "frame": frame, "after_frame": after_frame, "instances": instances}
        )

    def close(self) -> None:
        self._file.close()

    def _write(self, record: dict[str, object]) -> None:
        self._file.write(json.dumps(record, separators=(",", ":")) + "\n")
