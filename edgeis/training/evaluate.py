"""Held-out mask IoU of a Mask R-CNN on synthetic frames (``edgeis.scoring``)."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from edgeis.datasets import open_source
from edgeis.scoring import MetricAccumulator, Prediction, match_instances
from edgeis.server.models.inputs import image_tensor
from edgeis.server.models.outputs import outputs_to_predictions
from edgeis.server.models.resize import MIN_RESIZE_PX
from edgeis.training.split import (
    FRAMES_PER_SEQUENCE,
    HELD_OUT_FRAMES,
    HELD_OUT_SPECS,
    MOTIONS,
    PRESETS,
    is_held_out,
)

if TYPE_CHECKING:  # the server's segmenters (and zenoh behind their config) load only when used
    from edgeis.server.segmenters import Segmenter


def score_frames(
    predict: Callable[[np.ndarray, int], list[Prediction]],
    specs: Sequence[str],
    frames: Sequence[int],
) -> dict[str, float | int]:
    """Mean mask IoU, false rates and counts of ``predict(image (H, W, 3) uint8 BGR, frame
    index)`` against the ground truth of ``frames`` of each spec."""
    accumulator = MetricAccumulator()
    for spec in specs:
        source = open_source(spec)
        for index in frames:
            frame = source.frame(index)
            assert frame.truth is not None, f"{spec} has no ground truth"
            accumulator.add(match_instances(predict(frame.image, index), frame.truth))
    return accumulator.summary()


@torch.inference_mode()
def held_out_score(
    model: torch.nn.Module,
    specs: Sequence[str] = HELD_OUT_SPECS,
    frames: Sequence[int] = HELD_OUT_FRAMES,
    *,
    score_threshold: float = 0.5,
) -> dict[str, float | int]:
    """Mean mask IoU, false rates and counts of ``model`` on ``frames`` of each spec."""

    def predict(image: np.ndarray, index: int) -> list[Prediction]:
        output = model([image_tensor(image)])[0]
        return outputs_to_predictions(output, score_threshold=score_threshold)

    was_training = model.training
    model.eval()
    try:
        return score_frames(predict, specs, frames)
    finally:
        model.train(was_training)


def score_segmenter(
    segmenter: Segmenter, specs: Sequence[str], frames: Sequence[int]
) -> dict[str, float | int]:
    """Held-out scores of a server segmenter, called as the server calls it (its own resize,
    weights precision and score threshold)."""
    from edgeis.server.segmenters import SegmentationTask

    def predict(image: np.ndarray, index: int) -> list[Prediction]:
        (found,) = segmenter.segment([SegmentationTask(image=image, frame_id=index)])
        return [Prediction(d.class_id, d.mask) for d in found]

    return score_frames(predict, specs, frames)


def score_checkpoint(
    weights: Path,
    specs: Sequence[str],
    frames: Sequence[int],
    *,
    score_threshold: float = 0.5,
    min_size: int | None = None,
    max_size: int | None = None,
    backbone_bf16: bool = False,
) -> dict[str, float | int]:
    """Held-out scores of a segmenter checkpoint, run exactly as the server runs it
    (``MaskRCNNSegmenter``: its resize unless ``min_size`` / ``max_size`` replace it, fp16
    weights, score threshold, ``backbone_bf16``: its backbone in bfloat16)."""
    from edgeis.server.segmenters.maskrcnn import MaskRCNNConfig, MaskRCNNSegmenter

    config = MaskRCNNConfig(
        weights=weights,
        score_threshold=score_threshold,
        min_size=min_size,
        max_size=max_size,
        backbone_bf16=backbone_bf16,
    )
    return score_segmenter(MaskRCNNSegmenter(config), specs, frames)


def scene_specs(seeds: str, presets: Sequence[str] = PRESETS) -> list[str]:
    """Held-out scene specs for ``seeds`` ("FIRST-LAST", below 1000): each of ``presets`` (by
    default every one), each seed's camera motion drawn as the wider evaluation draws it.
    Raises SystemExit on bad seeds or presets."""
    unknown = [p for p in presets if p not in PRESETS]
    if unknown or not presets:
        raise SystemExit(f"--presets {','.join(presets)}: give some of {','.join(PRESETS)}")
    parts = seeds.split("-")
    if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
        raise SystemExit(f"--seeds {seeds!r}: give FIRST-LAST, e.g. 2-9")
    first, last = int(parts[0]), int(parts[1])
    if not all(is_held_out(seed) for seed in (first, last)) or first > last:
        raise SystemExit(f"--seeds {seeds}: give held-out seeds (below 1000), FIRST <= LAST")
    return [
        f"synthetic:{preset}:seed={seed}:motion={MOTIONS[seed % len(MOTIONS)]}"
        for preset in presets
        for seed in range(first, last + 1)
    ]


def parse_sizes(text: str) -> list[int]:
    """Comma-separated resize sizes (pixels, each >= MIN_RESIZE_PX), for argparse."""
    parts = text.split(",")
    if not all(p.strip().isdigit() and int(p) >= MIN_RESIZE_PX for p in parts):
        raise argparse.ArgumentTypeError(
            f"{text!r}: give comma-separated sizes >= {MIN_RESIZE_PX} pixels"
        )
    return [int(p) for p in parts]


def spread_frames(count: int) -> list[int]:
    """``count`` frame indices evenly spread over a synthetic sequence."""
    step = FRAMES_PER_SEQUENCE // count
    return [step // 2 + step * n for n in range(count)]


def add_scene_arguments(parser: argparse.ArgumentParser, *, seeds: str, role: str) -> None:
    """The flags every scoring command shares: ``--weights``, ``--seeds`` (``role`` names what
    the seeds are for), ``--frames`` per scene, ``--presets`` and torch ``--threads``."""
    parser.add_argument("--weights", type=Path, required=True)
    parser.add_argument("--seeds", default=seeds, help=f"{role} scene seeds, FIRST-LAST")
    parser.add_argument("--frames", type=int, default=6, help="frames per scene, evenly spread")
    parser.add_argument(
        "--presets", default=",".join(PRESETS), help="comma-separated scene presets (all)"
    )
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")


def scenes_from_args(args: argparse.Namespace) -> tuple[list[str], list[int]]:
    """The scene specs and frame indices ``add_scene_arguments``' flags name; sets torch's
    threads. Raises SystemExit on bad seeds or frame counts."""
    specs = scene_specs(args.seeds, [p.strip() for p in args.presets.split(",") if p.strip()])
    if not 1 <= args.frames <= FRAMES_PER_SEQUENCE:
        raise SystemExit(f"--frames {args.frames}: give 1..{FRAMES_PER_SEQUENCE}")
    torch.set_num_threads(args.threads)
    return specs, spread_frames(args.frames)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m edgeis.training.evaluate --weights PATH [--seeds 2-9] [--frames 6]
    [--score-threshold 0.5] [--min-size N --max-size N]``: a wider held-out score than the
    periodic one, over every preset and camera motion."""
    parser = argparse.ArgumentParser(prog="python -m edgeis.training.evaluate")
    add_scene_arguments(parser, seeds="2-9", role="held-out")
    parser.add_argument(
        "--score-threshold", type=float, default=0.5, help="detections below it are dropped"
    )
    parser.add_argument("--min-size", type=int, help="resize's short side (the checkpoint's)")
    parser.add_argument("--max-size", type=int, help="resize's long side (the checkpoint's)")
    parser.add_argument(
        "--backbone-bf16", action="store_true", help="the backbone in bfloat16, as served with it"
    )
    args = parser.parse_args(argv)
    specs, frames = scenes_from_args(args)
    if not 0.0 <= args.score_threshold <= 1.0:
        raise SystemExit(f"--score-threshold {args.score_threshold}: give a score in 0..1")
    for flag, size in (("--min-size", args.min_size), ("--max-size", args.max_size)):
        if size is not None and size < MIN_RESIZE_PX:
            raise SystemExit(f"{flag} {size}: give at least {MIN_RESIZE_PX} pixels")
    summary = score_checkpoint(
        args.weights,
        specs,
        frames,
        score_threshold=args.score_threshold,
        min_size=args.min_size,
        max_size=args.max_size,
        backbone_bf16=args.backbone_bf16,
    )
    header = {
        "weights": str(args.weights),
        "scenes": len(specs),
        "frames_per_scene": args.frames,
        "score_threshold": args.score_threshold,
        "min_size": args.min_size,
        "max_size": args.max_size,
        "backbone_bf16": args.backbone_bf16,
    }
    print(json.dumps({**header, **summary}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
