"""``edgeis bench edge``: what contour-instructed inference (paper IV) saves, on the same frames.

Variants, each cumulative over the previous one: ``vanilla`` (stock Mask R-CNN), ``+anchors``
(IV-A dynamic anchor placement), ``+pruning`` (IV-B RoI pruning), ``+backbone`` (beyond the
paper: backbone restricted to the regions' crop). Per variant: median RPN, second-stage ("heads":
box and mask heads with RoI pooling) and total ms per frame, mean RoIs entering the box head,
the share of feature-map cells the RPN head evaluated (``rpn_cells_share``: what the priors
leave to compute, of the maps it ran on; 1.0 for the stock RPN), and mean mask IoU of its output
against the vanilla output and against ground truth. Then throughput of the ``+pruning`` model
for batch sizes 1, 2, 4, 8 over the same frames.
IoU against vanilla: every vanilla detection (score >= 0.5) is matched one-to-one within its class
to the variant's (Hungarian, as ``edgeis.scoring``); unmatched ones count 0. The same
over vanilla's true detections only (``iou_vs_vanilla_true``: those matched to a ground-truth
object at IoU >= TRUE_DETECTION_IOU) tells a variant that changes the masks of real objects from
one that drops vanilla's false positives (which lowers the first and not the second).

Priors come from ground truth, perturbed the way transfer on the device errs: each instance of
at least 64 px gets its mask's box, shifted by N(0, ``shift`` x box size) on each axis and scaled by
exp(N(0, ``scale``)) about its centre; with probability ``unknown`` an instance is sent as a
new-content box (class unknown) instead of a known object. The perturbation is seeded.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch
from torchvision.models.detection.generalized_rcnn import GeneralizedRCNN

from edgeis.datasets import Frame, GroundTruth, open_source
from edgeis.provenance import cpu_model
from edgeis.scoring import (
    DEFAULT_MIN_VISIBLE_PX,
    MetricAccumulator,
    Prediction,
    agreement,
    match_instances,
)
from edgeis.server.config import SegmenterConfig, ServerConfig
from edgeis.server.hardware import (
    BATCH_MARGIN,
    CALIBRATION_ROUNDS,
    BatchTimes,
    batch_candidates,
    choose_batch,
    measure_batches,
)
from edgeis.server.models.accelerated import accelerate
from edgeis.server.models.inputs import image_tensor
from edgeis.server.models.outputs import drop_scores_below, outputs_to_predictions
from edgeis.server.models.priors import Priors, border_boxes, prior_targets
from edgeis.server.models.settings import VANILLA, AccelerationConfig
from edgeis.server.models.stage_timing import StageTimer
from edgeis.server.segmenters.maskrcnn import (
    ARCHITECTURES,
    build_maskrcnn,
    default_weights_path,
    load_state,
    read_checkpoint,
    serving_layout,
)

TRUE_DETECTION_IOU = 0.5
# The server's default (MaskRCNNConfig.score_threshold): the model drops detections under it
# before its mask head, as served (``drop_scores_below``), and what is scored is what it keeps.
SCORE_THRESHOLD = 0.5

VARIANTS = (
    ("vanilla", VANILLA),
    ("+anchors", AccelerationConfig(anchors=True, pruning=False, backbone=False)),
    ("+pruning", AccelerationConfig(anchors=True, pruning=True, backbone=False)),
    ("+backbone", AccelerationConfig(anchors=True, pruning=True, backbone=True)),
)
ACCELERATED = "+pruning"  # the variant the server runs, and the batching test times
BATCH_SIZES = (1, 2, 4, 8)


@dataclass(frozen=True, kw_only=True)
class PriorNoise:
    """shift: std of the box shift, share of box size. scale: std of the log scale factor.
    unknown: probability an instance is sent as new content. seed: the perturbation's seed."""

    shift: float = 0.05
    scale: float = 0.05
    unknown: float = 0.1
    seed: int = 0


def perturbed_priors(truth: GroundTruth, noise: PriorNoise, rng: np.random.Generator) -> Priors:
    """Priors of one frame from its ground truth, perturbed as in the module docstring, with
    the frame's border strips as the server adds them."""
    known, unknown = [], []
    h, w = truth.shape
    for k in truth.visible_ids(DEFAULT_MIN_VISIBLE_PX):
        ys, xs = np.nonzero(truth.instance_map == k)
        x0, y0, x1, y1 = xs.min(), ys.min(), xs.max() + 1.0, ys.max() + 1.0
        bw, bh = x1 - x0, y1 - y0
        cx = (x0 + x1) / 2 + rng.normal(0, noise.shift) * bw
        cy = (y0 + y1) / 2 + rng.normal(0, noise.shift) * bh
        s = float(np.exp(rng.normal(0, noise.scale)))
        box = (
            float(np.clip(cx - s * bw / 2, 0, w)),
            float(np.clip(cy - s * bh / 2, 0, h)),
            float(np.clip(cx + s * bw / 2, 0, w)),
            float(np.clip(cy + s * bh / 2, 0, h)),
        )
        if rng.random() < noise.unknown:
            unknown.append(box)
        else:
            known.append((int(truth.classes[k]), box))
    return prior_targets(known, unknown + border_boxes(w, h, AccelerationConfig().border_share))


def load_model(
    weights: str, *, min_size: int | None, max_size: int | None
) -> tuple[torch.nn.Module, str]:
    """A Mask R-CNN for ``weights``: "default" (the bundled model), a checkpoint path, or
    "random:<arch>" (untrained, synthetic classes: plumbing checks only). Returns (model, name)."""
    if weights.startswith("random:"):
        arch = weights.removeprefix("random:")
        if arch not in ARCHITECTURES:
            raise ValueError(
                f"unknown architecture {arch!r} in {weights!r}; known: {ARCHITECTURES}"
            )
        torch.manual_seed(0)
        sizes = {"resnet50-fpn": (480, 640), "compact-fpn": (256, 342)}[arch]
        model = build_maskrcnn(
            arch, 5, min_size=min_size or sizes[0], max_size=max_size or sizes[1]
        )
        return model, f"{weights} (untrained: timings and plumbing only)"
    path = default_weights_path() if weights == "default" else Path(weights)
    checkpoint = read_checkpoint(path, None)
    model = build_maskrcnn(
        checkpoint.arch,
        len(checkpoint.class_names),
        min_size=min_size or checkpoint.min_size,
        max_size=max_size or checkpoint.max_size,
    )
    load_state(model, checkpoint.state_dict, str(path))
    return model, str(path)


def run_variants(
    models: dict[str, GeneralizedRCNN],
    frames: list[Frame],
    priors: list[Priors],
    repeats: int = 1,
) -> list[dict[str, float | str]]:
    """Per variant (``models``, keyed by the names of VARIANTS): medians of rpn/heads/total ms,
    mean RoIs, IoU vs vanilla and vs ground truth.

    The variants are interleaved: each frame is run by every variant (in an order that rotates
    from frame to frame) ``repeats`` times before the next frame, so load on the machine hits all
    variants alike. Accuracy is taken from the first repeat."""
    images = [image_tensor(f.image) for f in frames]
    names = [name for name, _ in VARIANTS]
    timer = StageTimer()
    for name in names:
        timer.attach(models[name])
        run_variant(models[name], name, images[:1], priors[:1])  # warm-up
    times = {name: {"rpn": [], "heads": [], "total": [], "rois": [], "cells": []} for name in names}
    vs_vanilla: dict[str, list[float]] = {name: [] for name in names}
    vs_vanilla_true: dict[str, list[float]] = {name: [] for name in names}
    vs_gt = {name: MetricAccumulator() for name in names}
    for index, (frame, image, prior) in enumerate(zip(frames, images, priors, strict=True)):
        outputs: dict[str, list[Prediction]] = {}
        for repeat in range(repeats):
            shift = (index + repeat) % len(names)
            for name in names[shift:] + names[:shift]:
                timer.take()
                start = time.perf_counter()
                output = run_variant(models[name], name, [image], [prior])
                elapsed = (time.perf_counter() - start) * 1000.0
                stage = timer.take()
                for key, value in (
                    ("rpn", stage.rpn_ms),
                    ("heads", stage.heads_ms),
                    ("total", elapsed),
                    ("rois", float(stage.rois)),
                    ("cells", stage.rpn_cells / stage.rpn_cells_total),
                ):
                    times[name][key].append(value)
                if repeat == 0:
                    outputs[name] = outputs_to_predictions(
                        output[0], score_threshold=SCORE_THRESHOLD
                    )
        true = true_detections(outputs["vanilla"], frame.truth)
        for name in names:
            per_detection = agreement(outputs["vanilla"], outputs[name])
            vs_vanilla[name] += per_detection
            vs_vanilla_true[name] += [per_detection[i] for i in true]
            if frame.truth is not None:
                vs_gt[name].add(match_instances(outputs[name], frame.truth))
    timer.detach()
    return [
        {
            "name": name,
            "rpn_ms": statistics.median(times[name]["rpn"]),
            "heads_ms": statistics.median(times[name]["heads"]),
            "total_ms": statistics.median(times[name]["total"]),
            "rois": float(np.mean(times[name]["rois"])),
            "rpn_cells_share": float(np.mean(times[name]["cells"])),
            "iou_vs_vanilla": (
                float(np.mean(vs_vanilla[name])) if vs_vanilla[name] else float("nan")
            ),
            "iou_vs_vanilla_true": (
                float(np.mean(vs_vanilla_true[name])) if vs_vanilla_true[name] else float("nan")
            ),
            "iou_vs_gt": vs_gt[name].mean_iou if vs_gt[name].count else float("nan"),
        }
        for name in names
    ]


def run_variant(
    model: GeneralizedRCNN, name: str, images: list[torch.Tensor], priors: list[Priors]
) -> list[dict[str, torch.Tensor]]:
    """``model``'s outputs for ``images``; the vanilla variant is given no priors."""
    return model(images) if name == "vanilla" else model(images, priors)


def true_detections(detections: list[Prediction], truth: GroundTruth | None) -> list[int]:
    """Indices (ascending) of ``detections`` matched to a ground-truth object at IoU >=
    TRUE_DETECTION_IOU (none without ground truth)."""
    if truth is None:
        return []
    score = match_instances(detections, truth)
    return sorted(i for k, i in score.matches.items() if score.ious[k] >= TRUE_DETECTION_IOU)


def run_batching(
    model: GeneralizedRCNN,
    frames: list[Frame],
    priors: list[Priors],
    rounds: int = CALIBRATION_ROUNDS,
) -> BatchTimes:
    """Frames per second over the first 8 frames (cycled) served in batches of 1, 2, 4, 8, by
    the server's own calibration (``edgeis.server.hardware.measure_batches``)."""
    images = [image_tensor(frames[i % len(frames)].image) for i in range(max(BATCH_SIZES))]
    chosen = [priors[i % len(priors)] for i in range(max(BATCH_SIZES))]
    return measure_batches(
        lambda indices: model([images[i] for i in indices], [chosen[i] for i in indices]),
        len(images),
        BATCH_SIZES,
        rounds,
    )


def served_models(
    weights: str,
    device: torch.device,
    *,
    min_size: int | None = None,
    max_size: int | None = None,
    backbone_bf16: bool = False,
) -> tuple[dict[str, GeneralizedRCNN], str]:
    """``load_model``'s model as the server runs it, one per variant of VARIANTS (by name),
    all sharing its weights: detections under the server's score threshold dropped early, eval
    mode on ``device``, in the serving memory layout (``backbone_bf16``: its backbone in
    bfloat16), the variant's accelerated parts in place. Returns (models, weights name)."""
    model, name = load_model(weights, min_size=min_size, max_size=max_size)
    drop_scores_below(model, SCORE_THRESHOLD)
    model = serving_layout(model.to(device).eval(), device, backbone_bf16=backbone_bf16)
    return {variant: accelerate(model, config).eval() for variant, config in VARIANTS}, name


def bench_frames(spec: str, count: int, noise: PriorNoise) -> tuple[list[Frame], list[Priors]]:
    """``count`` frames evenly spread over source ``spec`` and their priors, perturbed from the
    ground truth by ``noise`` (its seed seeds the perturbation); ValueError for frames without
    ground truth."""
    source = open_source(spec)
    step = max(1, len(source) // count)
    frames = [source.frame(i * step) for i in range(count)]
    rng = np.random.default_rng(noise.seed)
    priors = [perturbed_priors(f.truth, noise, rng) for f in frames if f.truth is not None]
    if len(priors) != len(frames):
        raise ValueError(f"{spec} has frames without ground truth; priors need it")
    return frames, priors


def bench_edge(args: argparse.Namespace) -> int:
    """Run the benchmark, print the table and ratios, write the JSON; 0 on success."""
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    models, name = served_models(
        args.weights,
        device,
        min_size=args.min_size,
        max_size=args.max_size,
        backbone_bf16=args.backbone_bf16,
    )
    noise = replace(PriorNoise(), seed=args.noise_seed)
    frames, priors = bench_frames(args.source, args.frames, noise)
    with torch.inference_mode():
        variants = run_variants(models, frames, priors, args.repeats)
        times = run_batching(models[ACCELERATED], frames, priors, args.batch_rounds)
    description = (
        f"{torch.cuda.get_device_name(device)}"
        if device.type == "cuda"
        else f"{cpu_model()}, {args.threads} thread(s)"
    )
    ratios = times.against_single()
    batching = [
        {"batch": b, "frames_per_s": fps, "against_single": ratios[b]}
        for b, fps in times.frames_per_s().items()
    ]
    # The batch limit edgeis-server's start-up measurement picks from these figures: among the
    # sizes it would try (its default max_batch), by the same rule.
    candidates = batch_candidates(ServerConfig().max_batch)
    chosen = choose_batch(BatchTimes({b: times.rounds[b] for b in candidates}))
    result = {
        "variants": variants,
        "batching": batching,
        "chosen_batch": chosen,
        "device": description,
        "weights": name,
        "backbone_bf16": args.backbone_bf16,
        "source": args.source,
        "frames": len(frames),
        "accelerated_default": SegmenterConfig().accelerate,  # what edgeis-server serves
    }
    precision = ", bfloat16 backbone" if args.backbone_bf16 else ""
    print(f"weights {name}{precision}; {len(frames)} frames of {args.source}; {description}")
    base = variants[0]
    for row in variants:
        ratios = {k: row[k] / base[k] for k in ("rpn_ms", "heads_ms", "total_ms")}
        print(
            f"{row['name']:>10}  rpn {row['rpn_ms']:7.1f} ms ({ratios['rpn_ms']:.2f})  "
            f"heads {row['heads_ms']:7.1f} ms ({ratios['heads_ms']:.2f})  "
            f"total {row['total_ms']:7.1f} ms ({ratios['total_ms']:.2f})  rois {row['rois']:6.1f}  "
            f"cells {row['rpn_cells_share']:.2f}  "
            f"IoU vs vanilla {row['iou_vs_vanilla']:.3f} (its true detections "
            f"{row['iou_vs_vanilla_true']:.3f})  vs GT {row['iou_vs_gt']:.3f}"
        )
    for row in batching:
        print(f"batch {row['batch']}: {row['frames_per_s']:.2f} frames/s "
              f"({row['against_single']:.2f} x batch 1 in the same rounds)")  # fmt: skip
    print(f"chosen batch limit: {chosen} (the smallest of {', '.join(map(str, candidates))} "
          f"within {BATCH_MARGIN:.0%} of the best)")  # fmt: skip
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
    return 0


def add_edge_arguments(edge: argparse.ArgumentParser) -> None:
    """``edgeis bench edge`` flags."""
    edge.add_argument(
        "--weights", default="default", help='"default", a checkpoint path, or "random:<arch>"'
    )
    edge.add_argument("--frames", type=int, default=20, help="frames of the scene timed")
    edge.add_argument("--json", default="", help="write the results to this file (JSON)")
    edge.add_argument(
        "--source", default="synthetic:medium:seed=7", help="a held-out scene (seed < 1000)"
    )
    edge.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    edge.add_argument("--device", default="cpu", help="torch device, e.g. cpu or cuda")
    edge.add_argument(
        "--min-size", type=int, help="model resize, short side px (default: the checkpoint's)"
    )
    edge.add_argument(
        "--max-size", type=int, help="model resize, long side px (default: the checkpoint's)"
    )
    edge.add_argument("--noise-seed", type=int, default=0, help="seed of the priors' noise")
    edge.add_argument(
        "--backbone-bf16", action="store_true", help="the backbone in bfloat16, as served with it"
    )
    edge.add_argument(
        "--repeats", type=int, default=1, help="timed runs of each variant per frame (interleaved)"
    )
    edge.add_argument(
        "--batch-rounds",
        type=int,
        default=CALIBRATION_ROUNDS,
        help="rounds of the batching test, the sizes interleaved in each (as the server's own)",
    )
