"""What a device knows of its own error: its signals against its shown IoU in a field run.

    python -m edgeis.evaluation.field.signals --devices 8 --mix wifi-5ghz:5,lte:3 \\
        --seconds 10 --order need --lte-traces DIR --json out.json

One field (``edgeis field``'s engine, the ``edgeis`` system, device steps fixed at 15 / 9 / 5 ms,
one ``agx-xavier`` edge) records, for every device frame scored after the first result, the
mean IoU of the masks shown and what the device knows then: its new-content share, the mean
transfer confidence, motion and age (frames) of its masks, the share of them it takes as
dynamic, and the count of its masks. Beside those, ``unmasked`` counts the objects in view that
no shown mask matched, which only the ground truth knows. It prints each one's correlation with
the frame's IoU and the share of the IoU's variance a least-squares fit on the device's own
signals explains: how well an order by the device's estimate of its error could follow the
ground-truth ``oracle`` order (``edgeis field --order oracle``).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from edgeis.client.pipeline import FrameShown, PipelineObserver
from edgeis.evaluation.field.command import device_specs
from edgeis.evaluation.field.costs import resolve_cost_model
from edgeis.evaluation.field.device import FieldDevice, mask_ages
from edgeis.evaluation.field.edge import FIELD_ORDERS
from edgeis.evaluation.field.engine import DeviceTiming, EdgeSpec, FieldConfig, FieldWorld
from edgeis.evaluation.systems import SYSTEMS
from edgeis.netem.mix import parse_mix
from edgeis.runtime import CommandParser

DEVICE_SIGNALS = ("new_content_share", "confidence", "motion", "dynamic_share", "age_frames",
                  "masks")  # fmt: skip
TRUTH_ONLY = ("unmasked",)
MOTION_CAP = 3.0  # a mask that lost its object reads inf motion; capped for the fit


class SignalLog(PipelineObserver):
    """Appends one row per scored frame of ``device`` (after its first result) to ``rows``;
    attached after the device's ``Scoring``, so its score is the frame's."""

    def __init__(self, device: FieldDevice, rows: list[dict[str, float]]) -> None:
        self.device = device
        self.rows = rows

    def frame_shown(self, event: FrameShown) -> None:
        score = self.device.scoring.last
        signals = event.step.signals
        if score is None or not signals.has_edge_result or not score.ious:
            return
        objects = signals.objects

        def mean(values: Sequence[float]) -> float:
            return float(np.mean(values)) if len(values) else 0.0

        self.rows.append({
            "iou": self.device.shown_iou(),
            "new_content_share": signals.new_content_share,
            "confidence": mean([o.confidence for o in objects]),
            "motion": mean([min(o.pose_change, MOTION_CAP) for o in objects]),
            "dynamic_share": mean([float(o.dynamic) for o in objects]),
            "age_frames": mean(mask_ages(event.step)),
            "masks": float(len(objects)),
            "unmasked": float(sum(1 for v in score.ious.values() if v == 0.0)),
        })  # fmt: skip


def analyse(rows: Sequence[dict[str, float]]) -> dict[str, object]:
    """Correlations with the frame's IoU, and the R^2 of a linear fit on the device's signals."""
    iou = np.array([r["iou"] for r in rows])
    correlation = {}
    for name in (*DEVICE_SIGNALS, *TRUTH_ONLY):
        x = np.array([r[name] for r in rows])
        correlation[name] = float(np.corrcoef(x, iou)[0, 1]) if x.std() > 0 else 0.0
    design = np.c_[np.array([[r[n] for n in DEVICE_SIGNALS] for r in rows]), np.ones(len(rows))]
    coefficients, *_ = np.linalg.lstsq(design, iou, rcond=None)
    residual = iou - design @ coefficients
    explained = 1.0 - float((residual**2).sum() / ((iou - iou.mean()) ** 2).sum())
    return {"frames": len(rows), "mean_iou": float(iou.mean()), "correlation": correlation,
            "device_fit_r2": explained}  # fmt: skip


def run(args: argparse.Namespace) -> dict[str, object]:
    config = FieldConfig(
        system=SYSTEMS["edgeis"],
        devices=device_specs(args.devices, parse_mix(args.mix), args.dataset, args.lte_traces,
                             args.seconds),
        edge=resolve_cost_model("agx-xavier", ciia="paper"), seconds=args.seconds,
        server=EdgeSpec(max_batch=1, order=args.order),
        timing=DeviceTiming(measured=False, process_ms=15.0, prepare_ms=9.0, accept_ms=5.0),
    )  # fmt: skip
    world = FieldWorld(config)
    rows: list[dict[str, float]] = []
    for device in world.devices:
        device.pipeline.observers.append(SignalLog(device, rows))
    world.run()
    if not rows:
        raise ValueError("no frame was scored after a result; run longer")
    return {**analyse(rows), "devices": args.devices, "mix": args.mix, "seconds": args.seconds,
            "order": args.order}  # fmt: skip


def main(argv: Sequence[str] | None = None) -> int:
    parser = CommandParser(prog="python -m edgeis.evaluation.field.signals",
                           description=__doc__.split("\n")[0])  # fmt: skip
    parser.add_argument("--devices", type=int, default=8)
    parser.add_argument("--mix", default="wifi-5ghz:5,lte:3")
    parser.add_argument("--dataset", default="synthetic:medium")
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--order", choices=FIELD_ORDERS, default="need")
    parser.add_argument("--lte-traces", type=Path, help="mahimahi traces for the LTE devices")
    parser.add_argument("--json", type=Path, help="write the figures here")
    args = parser.parse_args(argv)
    try:
        if args.devices < 1 or args.seconds <= 0:
            raise ValueError("--devices must be >= 1 and --seconds > 0")
        document = run(args)
    except ValueError as error:
        print(f"{parser.prog}: {error}", file=sys.stderr)
        return 2
    print(f"{document['frames']} frames, mean IoU {document['mean_iou']:.3f}")
    for name, value in document["correlation"].items():  # type: ignore[union-attr]
        known = "ground truth" if name in TRUTH_ONLY else "device"
        print(f"  {name:>18} ({known}): correlation with IoU {value:+.3f}")
    print(f"  linear fit on the device's signals explains {document['device_fit_r2']:.2f}")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(document, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
