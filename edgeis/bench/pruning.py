"""Benchmark: the server-side cost of the device's regions, by how many regions a request names.

RoI pruning (``edgeis.server.models.roi_pruning.prune_proposals``) and the RPN's window planning
(``PriorGuidedRPN.windows_for``) run on every accelerated request, on top of the model's own
work, so their cost should not grow with the device's objects. 300 random proposals (the RPN's
post-NMS count), ``--regions`` known objects plus the two border strips of a 448 x 320 input;
median of ``--calls`` calls on one thread, after one warm-up call.

    python -m edgeis.bench.pruning [--regions 5,10,20,40 --calls 200]
"""

from __future__ import annotations

import argparse
from functools import partial

import torch

from edgeis.bench.timing import median_ms
from edgeis.server.models.anchor_placement import PriorGuidedRPN
from edgeis.server.models.compact import build_compact_maskrcnn
from edgeis.server.models.priors import prior_targets
from edgeis.server.models.roi_pruning import prune_proposals
from edgeis.server.models.settings import AnchorPlacementConfig, RoIPruningConfig

WIDTH, HEIGHT = 448, 320
PROPOSALS = 300


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m edgeis.bench.pruning", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--regions", default="5,10,20,40", help="known objects per request")
    parser.add_argument("--calls", type=int, default=200)
    args = parser.parse_args(argv)
    try:
        counts = [int(n) for n in args.regions.split(",")]
    except ValueError:
        parser.error(f"--regions takes comma-separated integers, got {args.regions!r}")
    if args.calls < 1 or any(n < 1 for n in counts):
        parser.error("--calls and every --regions count must be at least 1")
    torch.set_num_threads(1)
    generator = torch.Generator().manual_seed(1)
    corners = torch.rand(PROPOSALS, 2, generator=generator) * torch.tensor([WIDTH, HEIGHT])
    sides = 8 + torch.rand(PROPOSALS, 2, generator=generator) * 90
    proposals = torch.cat([corners, corners + sides], dim=1)
    model = build_compact_maskrcnn(num_classes=5).eval()
    rpn = PriorGuidedRPN.from_rpn(model.rpn, AnchorPlacementConfig())
    grids = [(HEIGHT // s, WIDTH // s) for s in (4, 8, 16, 32, 64)]
    strides = [(s, s) for s in (4, 8, 16, 32, 64)]
    strips = [(0.0, 0.0, float(WIDTH), 32.0), (0.0, HEIGHT - 32.0, float(WIDTH), float(HEIGHT))]
    config = RoIPruningConfig()
    print(f"{'regions':>8}  {'pruning ms':>10}  {'windows ms':>10}")
    for count in counts:
        places = torch.rand(count, 2, generator=generator) * torch.tensor([WIDTH - 60, HEIGHT - 70])
        known = [(1, (x, y, x + 50.0, y + 60.0)) for x, y in places.tolist()]
        prior = prior_targets(known, strips)
        prune = partial(prune_proposals, proposals, prior, config)
        plan = partial(rpn.windows_for, prior["boxes"], (HEIGHT, WIDTH), grids, strides)
        prune(), plan()  # warm-up
        pruning, windows = median_ms(prune, args.calls), median_ms(plan, args.calls)
        print(f"{count:>8}  {pruning:>10.3f}  {windows:>10.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
