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

    python -m edgeis.client.trace PATH [PATH ...]

prints each trace's summary (``summarise``): objects and mean IoU by the method that carried
them, those no shown mask matched before and after the first result, and when that came.
"""

from __future__ import annotations

import json
import sys
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from edgeis.client.interfaces import TrackedMask
from edgeis.runtime import CommandParser
from edgeis.scoring import FrameScore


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


MISSED = "missed"  # a scored object no shown mask matched


@dataclass(frozen=True)
class TraceSummary:
    """frames: frame lines; results: result lines; first_result_after: the frame after which
    the first result reached the tracker (None: none did); by_method: method (or MISSED) ->
    (objects, mean IoU) over the frames after that one; missed_before: objects scored before
    it (all missed)."""

    frames: int
    results: int
    first_result_after: int | None
    by_method: dict[str, tuple[int, float]]
    missed_before: int


def summarise(path: Path) -> TraceSummary:
    """The summary of one trace file; ValueError naming the line for a malformed one."""
    frames = results = missed_before = 0
    first: int | None = None
    ious: dict[str, list[float]] = defaultdict(list)
    with path.open(encoding="utf-8") as file:
        for number, line in enumerate(file, 1):
            try:
                record = json.loads(line)
                event = record["event"]
                if event == "result":
                    results += 1
                    first = record["after_frame"] if first is None else first
                elif event == "frame":
                    frames += 1
                    for scored in record["objects"]:
                        if first is None or record["index"] <= first:
                            missed_before += 1
                        else:
                            ious[scored["method"] or MISSED].append(float(scored["iou"]))
                else:
                    raise ValueError(f"unknown event {event!r}")
            except (ValueError, KeyError, TypeError) as error:
                raise ValueError(f"{path}:{number}: not a trace line ({error})") from error
    by_method = {m: (len(v), sum(v) / len(v)) for m, v in sorted(ious.items())}
    return TraceSummary(frames, results, first, by_method, missed_before)


def format_summary(path: Path, summary: TraceSummary) -> str:
    """A few lines of text for ``summary`` of the trace at ``path``."""
    lines = [
        f"{path}: {summary.frames} frames, {summary.results} results, the first after frame "
        f"{summary.first_result_after}; {summary.missed_before} objects scored before it"
    ]
    for method, (count, mean) in summary.by_method.items():
        lines.append(f"  {method:<12} {count:6d} objects  mean IoU {mean:.3f}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = CommandParser(
        prog="python -m edgeis.client.trace", description="summarise edgeis-client --trace files"
    )
    parser.add_argument("paths", type=Path, nargs="+")
    args = parser.parse_args(argv)
    for path in args.paths:
        try:
            print(format_summary(path, summarise(path)))
        except (OSError, ValueError) as error:
            print(f"edgeis.client.trace: {error}", file=sys.stderr)
            return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
