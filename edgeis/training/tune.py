"""Calibrate the segmenter's inference thresholds on validation scenes.

    python -m edgeis.training.tune --weights PATH [--seeds 100-107] [--frames 6]
        [--box-nms 0.5,0.6,0.7] [--mask-thresholds 0.4,0.45,0.5,0.55]
        [--score-thresholds 0.4,0.5]

Runs the checkpoint as the server does (``MaskRCNNSegmenter``: its resize and weights
precision) once per box-NMS threshold of the RoI heads, and scores every mask and score
threshold on those same outputs: mean mask IoU, false rates and false positives per setting.
Pick the seeds apart from the ones a result is reported on (the wider evaluation reports seeds
2-9; the default here, 100-107, is held out from training too), so the thresholds are not fitted
to the numbers they are judged by.
"""

from __future__ import annotations

import argparse
import itertools
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from edgeis.datasets import GroundTruth, open_source
from edgeis.evaluation.metrics import MetricAccumulator, match_instances
from edgeis.server.segmenters.maskrcnn import MaskRCNNConfig, MaskRCNNSegmenter
from edgeis.training.evaluate import outputs_to_predictions, scene_specs, spread_frames
from edgeis.training.split import FRAMES_PER_SEQUENCE


def _thresholds(text: str) -> list[float]:
    values = [float(x) for x in text.split(",")]
    if not values or not all(0.0 <= v <= 1.0 for v in values):
        raise argparse.ArgumentTypeError(f"{text!r}: give comma-separated values in 0..1")
    return values


@torch.inference_mode()
def sweep(
    segmenter: MaskRCNNSegmenter,
    scenes: Sequence[tuple[np.ndarray, GroundTruth]],
    box_nms: Sequence[float],
    mask_thresholds: Sequence[float],
    score_thresholds: Sequence[float],
) -> list[dict[str, float | int]]:
    """One row per (box_nms, mask_threshold, score_threshold): the settings and the scores of
    ``scenes`` ((H, W, 3) uint8 BGR image, its ground truth). The segmenter's RoI-heads NMS
    threshold is restored afterwards."""
    heads = segmenter.model.roi_heads
    original = heads.nms_thresh
    settings = list(itertools.product(mask_thresholds, score_thresholds))
    rows = []
    try:
        for nms in box_nms:
            heads.nms_thresh = nms
            accumulators = {setting: MetricAccumulator() for setting in settings}
            for image, truth in scenes:
                output = segmenter.raw_outputs([image])[0]
                for mask_threshold, score_threshold in settings:
                    predictions = outputs_to_predictions(
                        output, score_threshold=score_threshold, mask_threshold=mask_threshold
                    )
                    accumulators[mask_threshold, score_threshold].add(
                        match_instances(predictions, truth)
                    )
            for (mask_threshold, score_threshold), accumulator in accumulators.items():
                rows.append(
                    {
                        "box_nms": nms,
                        "mask_threshold": mask_threshold,
                        "score_threshold": score_threshold,
                        **accumulator.summary(),
                    }
                )
    finally:
        heads.nms_thresh = original
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m edgeis.training.tune")
    parser.add_argument("--weights", type=Path, required=True)
    parser.add_argument("--seeds", default="100-107", help="validation scene seeds, FIRST-LAST")
    parser.add_argument("--frames", type=int, default=6, help="frames per scene, evenly spread")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    parser.add_argument("--box-nms", type=_thresholds, default=[0.5, 0.6, 0.7])
    parser.add_argument("--mask-thresholds", type=_thresholds, default=[0.4, 0.45, 0.5, 0.55])
    parser.add_argument("--score-thresholds", type=_thresholds, default=[0.4, 0.5])
    parser.add_argument("--json", default="", help="also write the rows here")
    args = parser.parse_args(argv)
    specs = scene_specs(args.seeds)
    if not 1 <= args.frames <= FRAMES_PER_SEQUENCE:
        raise SystemExit(f"--frames {args.frames}: give 1..{FRAMES_PER_SEQUENCE}")
    torch.set_num_threads(args.threads)
    segmenter = MaskRCNNSegmenter(MaskRCNNConfig(weights=args.weights))
    scenes = []
    for spec in specs:
        source = open_source(spec)
        for index in spread_frames(args.frames):
            frame = source.frame(index)
            assert frame.truth is not None, f"{spec} has no ground truth"
            scenes.append((frame.image, frame.truth))
    rows = sweep(segmenter, scenes, args.box_nms, args.mask_thresholds, args.score_thresholds)
    for row in rows:
        print(
            f"box_nms {row['box_nms']:.2f}  mask {row['mask_threshold']:.2f}  "
            f"score {row['score_threshold']:.2f}:  mean IoU {row['mean_iou']:.4f}  "
            f"false@0.75 {row['false_rate_75']:.3f}  false positives {row['false_positives']}"
        )
    if args.json:
        Path(args.json).write_text(json.dumps({"seeds": args.seeds, "rows": rows}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
