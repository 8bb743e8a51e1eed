"""Benchmark: how a batch could use a CPU's cores. Frames/s of 8 frames served as single calls
and as one batch, on one and on two intra-op threads, and as one batch split into halves run by
two Python threads of one intra-op thread each (the accelerated model, its priors perturbed
from the ground truth as ``edgeis bench edge`` perturbs them; medians of ``--rounds``).

    python -m edgeis.bench.threads [--source synthetic:medium:seed=7 --rounds 3]
"""

from __future__ import annotations

import argparse
from concurrent.futures import ThreadPoolExecutor

import torch

from edgeis.bench.edge import ACCELERATED, PriorNoise, bench_frames, served_models
from edgeis.bench.timing import median_ms
from edgeis.server.models.inputs import image_tensor

FRAMES = 8


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--source", default="synthetic:medium:seed=7")
    parser.add_argument("--weights", default="default")
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args(argv)
    models, _ = served_models(args.weights, torch.device("cpu"))
    model = models[ACCELERATED]
    frames, priors = bench_frames(args.source, FRAMES, PriorNoise())
    images = [image_tensor(f.image) for f in frames]

    def infer(first: int, last: int, stride: int = 1) -> None:
        picked = range(first, last, stride)
        model([images[i] for i in picked], [priors[i] for i in picked])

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
