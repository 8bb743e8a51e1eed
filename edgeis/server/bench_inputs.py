"""Benchmark: a camera frame to the detection transform's batch, from a permuted (channels-last)
view against ``image_tensor``'s contiguous planes; medians of one run, and their ratio.

    python -m edgeis.server.bench_inputs [--width 640 --height 480 --min-size 304 --runs 50]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
from torchvision.models.detection.transform import GeneralizedRCNNTransform

from edgeis.benchmarking import median_ms
from edgeis.server.models.inputs import image_tensor

IMAGENET_MEAN = [0.485, 0.456, 0.406]
IMAGENET_STD = [0.229, 0.224, 0.225]


def permuted_view(image_bgr: np.ndarray) -> torch.Tensor:
    """The conversion ``image_tensor`` replaced: (3, H, W) RGB as a permuted view."""
    rgb = np.ascontiguousarray(image_bgr[:, :, ::-1])
    return torch.from_numpy(rgb).permute(2, 0, 1).float().div_(255.0)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--min-size", type=int, default=304)
    parser.add_argument("--runs", type=int, default=50)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (args.height, args.width, 3), dtype=np.uint8)
    max_size = args.min_size * args.width // args.height + 1
    transform = GeneralizedRCNNTransform(args.min_size, max_size, IMAGENET_MEAN, IMAGENET_STD)
    with torch.inference_mode():
        if not torch.equal(permuted_view(image), image_tensor(image)):
            raise AssertionError("the two conversions disagree")
        old = median_ms(lambda: transform([permuted_view(image)]), args.runs)
        new = median_ms(lambda: transform([image_tensor(image)]), args.runs)
    print(
        f"{args.width} x {args.height} -> short side {args.min_size}, {args.threads} thread(s): "
        f"permuted view {old:.2f} ms, contiguous planes {new:.2f} ms ({new / old:.2f} x)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
