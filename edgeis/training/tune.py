"""Calibrate the segmenter's inference settings on validation scenes.

    python -m edgeis.training.tune --weights PATH [--seeds 100-107] [--frames 6]
        [--sizes 256,304] [--box-nms 0.5,0.6,0.7] [--mask-thresholds 0.4,0.45,0.5,0.55]
        [--score-thresholds 0.4,0.5]

Runs the checkpoint as the server does (``MaskRCNNSegmenter``: its weights precision) once per
input resize (short side in pixels, the long side limit scaled alike; default: the checkpoint's
own) and box-NMS threshold of the RoI heads, and scores every mask and score threshold on those
same outputs: mean mask IoU, false rates and false positives per setting.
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
from edgeis.scoring import MetricAccumulator, match_instances
from edgeis.server.models.outputs import drop_scores_below, outputs_to_predictions
from edgeis.server.models.resize import scaled_long_side
from edgeis.server.segmenters.maskrcnn import MaskRCNNConfig, MaskRCNNSegmenter
from edgeis.training.evaluate import (
    add_scene_arguments,
    parse_sizes,
    scenes_from_args,
)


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
    sizes: Sequence[int] = (),
) -> list[dict[str, float | int]]:
    """One row per (size, box_nms, mask_threshold, score_threshold): the settings and the
    scores of ``scenes`` ((H, W, 3) uint8 BGR image, its ground truth). ``sizes``: short sides
    of the model's resize (pixels; empty: the model's own). The model keeps the detections that
    score at least the lowest of ``score_thresholds`` (``drop_scores_below``). The segmenter's
    resize and RoI-heads NMS and score thresholds are restored afterwards."""
    heads, transform = segmenter.model.roi_heads, segmenter.model.transform
    original = heads.nms_thresh, heads.score_thresh, transform.min_size, transform.max_size
    model_min, model_max = transform.min_size[0], transform.max_size
    resizes = [(s, scaled_long_side(model_min, model_max, s)) for s in sizes] or [
        (model_min, model_max)
    ]
    settings = list(itertools.product(mask_thresholds, score_thresholds))
    rows = []
    try:
        drop_scores_below(segmenter.model, min(score_thresholds))
        for (min_size, max_size), nms in itertools.product(resizes, box_nms):
            transform.min_size, transform.max_size = (min_size,), max_size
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
                        "min_size": min_size,
                        "max_size": max_size,
                        "box_nms": nms,
                        "mask_threshold": mask_threshold,
                        "score_threshold": score_threshold,
                        **accumulator.summary(),
                    }
                )
    finally:
        heads.nms_thresh, heads.score_thresh, transform.min_size, transform.max_size = original
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m edgeis.training.tune")
    add_scene_arguments(parser, seeds="100-107", role="validation")
    parser.add_argument(
        "--sizes", type=parse_sizes, default=[], help="short sides of the resize (default: its own)"
    )
    parser.add_argument("--box-nms", type=_thresholds, default=[0.5, 0.6, 0.7])
    parser.add_argument("--mask-thresholds", type=_thresholds, default=[0.4, 0.45, 0.5, 0.55])
    parser.add_argument("--score-thresholds", type=_thresholds, default=[0.4, 0.5])
    parser.add_argument("--json", default="", help="also write the rows here")
    args = parser.parse_args(argv)
    specs, frames = scenes_from_args(args)
    segmenter = MaskRCNNSegmenter(MaskRCNNConfig(weights=args.weights))
    scenes = []
    for spec in specs:
        source = open_source(spec)
        for index in frames:
            frame = source.frame(index)
            assert frame.truth is not None, f"{spec} has no ground truth"
            scenes.append((frame.image, frame.truth))
    rows = sweep(
        segmenter, scenes, args.box_nms, args.mask_thresholds, args.score_thresholds, args.sizes
    )
    for row in rows:
        print(
            f"size {row['min_size']}/{row['max_size']}  box_nms {row['box_nms']:.2f}  "
            f"mask {row['mask_threshold']:.2f}  "
            f"score {row['score_threshold']:.2f}:  mean IoU {row['mean_iou']:.4f}  "
            f"false@0.75 {row['false_rate_75']:.3f}  false positives {row['false_positives']}"
        )
    if args.json:
        Path(args.json).write_text(json.dumps({"seeds": args.seeds, "rows": rows}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
