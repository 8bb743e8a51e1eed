"""Benchmark: the memory layouts the server runs the model in, each against the stock one,
interleaved in one run (medians, and their ratio).

1. A frame into the detection transform's batch: from a permuted (channels-last) view of the
   interleaved image, against ``image_tensor``'s contiguous planes.
2. The whole model as torchvision lays it out, against ``serving_layout`` without folding
   the batch norms (channels-last backbone), ``serving_layout`` (batch norms folded too) and
   ``serving_layout`` with a bfloat16 backbone (``--backbone-bf16`` of the server), vanilla
   and with the paper's anchor placement and RoI pruning.

    python -m edgeis.bench.layout [--source synthetic:medium:seed=7 --frames 20]
"""

from __future__ import annotations

import argparse
import copy
import statistics
import time

import numpy as np
import torch
from torchvision.models.detection.generalized_rcnn import GeneralizedRCNN

from edgeis.bench.edge import (
    ACCELERATED,
    SCORE_THRESHOLD,
    VARIANTS,
    PriorNoise,
    bench_frames,
    load_model,
)
from edgeis.bench.timing import median_ms
from edgeis.datasets import open_source
from edgeis.server.models.accelerated import accelerate
from edgeis.server.models.inputs import image_tensor
from edgeis.server.models.outputs import drop_scores_below
from edgeis.server.segmenters.maskrcnn import serving_layout

SERVED = dict(VARIANTS)[ACCELERATED]  # anchor placement + RoI pruning


def permuted_view(image_bgr: np.ndarray) -> torch.Tensor:
    """The conversion ``image_tensor`` replaced: (3, H, W) RGB as a permuted view."""
    rgb = np.ascontiguousarray(image_bgr[:, :, ::-1])
    return torch.from_numpy(rgb).permute(2, 0, 1).float().div_(255.0)


def bench_inputs(model: torch.nn.Module, image: np.ndarray, runs: int) -> tuple[float, float]:
    """Median ms of ``model``'s transform on ``image`` converted both ways: (view, planes)."""
    if not torch.equal(permuted_view(image), image_tensor(image)):
        raise AssertionError("the two conversions disagree")
    transform = model.transform
    old = median_ms(lambda: transform([permuted_view(image)]), runs)
    new = median_ms(lambda: transform([image_tensor(image)]), runs)
    return old, new


def bench_models(source: str, frames: int, weights: str, repeats: int) -> dict[str, float]:
    """Median ms a frame of the stock layout, the served one without and with its batch norms
    folded and the served one with a bfloat16 backbone, vanilla and accelerated, each frame run
    by all eight in an order that rotates from frame to frame."""
    base, _ = load_model(weights, min_size=None, max_size=None)
    drop_scores_below(base, SCORE_THRESHOLD)
    cpu = torch.device("cpu")

    def copied() -> GeneralizedRCNN:
        return accelerate(copy.deepcopy(base), SERVED).eval()

    models = {
        "stock": copied(),
        "unfolded": serving_layout(copied(), cpu, fold_batch_norms=False),
        "served": serving_layout(copied(), cpu),
        "bf16": serving_layout(copied(), cpu, backbone_bf16=True),
    }
    picked, priors = bench_frames(source, frames, PriorNoise())
    images = [image_tensor(f.image) for f in picked]
    runs = [(layout, variant) for layout in models for variant in ("vanilla", "accelerated")]
    times: dict[tuple[str, str], list[float]] = {run: [] for run in runs}
    for model in models.values():  # warm-up
        model(images[:1])
    for repeat in range(repeats):
        for index, (image, prior) in enumerate(zip(images, priors, strict=True)):
            shift = (index + repeat) % len(runs)
            for layout, variant in runs[shift:] + runs[:shift]:
                start = time.perf_counter()
                if variant == "vanilla":
                    models[layout]([image])
                else:
                    models[layout]([image], [prior])
                times[(layout, variant)].append((time.perf_counter() - start) * 1e3)
    return {f"{layout} {variant}": statistics.median(v) for (layout, variant), v in times.items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--source", default="synthetic:medium:seed=7")
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--weights", default="default")
    parser.add_argument("--runs", type=int, default=50, help="transform calls per conversion")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    with torch.inference_mode():
        model, _ = load_model(args.weights, min_size=None, max_size=None)
        frame = open_source(args.source).frame(0).image
        old, new = bench_inputs(model.eval(), frame, args.runs)
        print(
            f"frame -> transform ({args.threads} thread(s)): permuted view {old:.2f} ms, "
            f"contiguous planes {new:.2f} ms ({new / old:.2f} x)"
        )
        ms = bench_models(args.source, args.frames, args.weights, args.repeats)
    for variant in ("vanilla", "accelerated"):
        stock, unfolded, served, bf16 = (
            ms[f"{layout} {variant}"] for layout in ("stock", "unfolded", "served", "bf16")
        )
        print(
            f"{variant:>11}: stock layout {stock:6.1f} ms, channels-last {unfolded:6.1f} ms "
            f"({unfolded / stock:.2f} x), batch norms folded too (serving_layout) {served:6.1f} "
            f"ms ({served / unfolded:.2f} x channels-last), with a bfloat16 backbone "
            f"{bf16:6.1f} ms ({bf16 / served:.2f} x serving_layout)"
        )
    print(
        "accelerated / vanilla: "
        + ", ".join(
            f"{layout} {ms[f'{layout} accelerated'] / ms[f'{layout} vanilla']:.3f}"
            for layout in ("stock", "unfolded", "served", "bf16")
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
