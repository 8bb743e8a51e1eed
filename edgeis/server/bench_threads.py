"""Benchmark: how a batch could use a CPU's cores. Frames/s of 8 frames served as single calls
and as one batch, on one and on two intra-op threads, and as one batch split into halves run by
two Python threads of one intra-op thread each (the accelerated model, its priors perturbed
from the ground truth as ``edgeis bench edge`` perturbs them; medians of ``--rounds``).

    python -m edgeis.server.bench_threads [--source synthetic:medium:seed=7 --rounds 3]
"""

from __future__ import annotations

import argparse
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import torch

from edgeis.benchmarking import median_ms
from edgeis.datasets import open_source
from edgeis.server.bench_edge import (
    SCORE_THRESHOLD,
    VARIANTS,
    PriorNoise,
    load_model,
    perturbed_priors,
)
from edgeis.server.models.accelerated import AcceleratedMaskRCNN, StageTimes
from edgeis.server.models.inputs import image_tensor
from edgeis.server.models.outputs import drop_scores_below
from edgeis.server.segmenters.maskrcnn import serving_layout

FRAMES = 8
ACCELERATED = VARIANTS[2][1]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--source", default="synthetic:medium:seed=7")
    parser.add_argument("--weights", default="default")
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args(argv)
    base, _ = load_model(args.weights, min_size=None, max_size=None)
    drop_scores_below(base, SCORE_THRESHOLD)
    model = AcceleratedMaskRCNN.from_model(base.eval(), ACCELERATED).eval()
    serving_layout(model, torch.device("cpu"))
    source = open_source(args.source)
    step = max(1, len(source) // FRAMES)
    frames = [source.frame(i * step) for i in range(FRAMES)]
    rng = np.random.default_rng(0)
    priors = [perturbed_priors(f.truth, PriorNoise(), rng) for f in frames if f.truth is not None]
    if len(priors) != FRAMES:
        raise ValueError(f"{args.source} has frames without ground truth; priors need it")
    images = [image_tensor(f.image) for f in frames]

    def infer(first: int, last: int, stride: int = 1) -> None:
        picked = range(first, last, stride)
        model.infer([images[i] for i in picked], [priors[i] for i in picked], StageTimes())

    def singles() -> None:
        for i in range(FRAMES):
            infer(i, i + 1)

    def batch() -> None:
        infer(0, FRAMES)

    with ThreadPoolExecutor(2) as pool, torch.inference_mode():

        def halves() -> None:
            for future in [pool.submit(infer, k, FRAMES, 2) for k in range(2)]:
                future.result()

        batch()  # warm-up
        rows = []
        for threads in (1, 2):
            torch.set_num_threads(threads)
            rows.append((f"single calls, {threads} thread(s)", median_ms(singles, args.rounds)))
            rows.append((f"one batch, {threads} thread(s)", median_ms(batch, args.rounds)))
        torch.set_num_threads(1)
        rows.append(("two halves on two Python threads, 1 each", median_ms(halves, args.rounds)))
    reference = FRAMES / rows[2][1] * 1e3  # single calls on two threads
    for name, ms in rows:
        fps = FRAMES / ms * 1e3
        print(f"{name:<44} {fps:6.2f} frames/s ({fps / reference:.2f} x two-thread single calls)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
