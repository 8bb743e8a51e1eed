"""``edgeis accel-eval``: contour-instructed inference (paper IV) on full sequences, as served.

A device (``DevicePipeline`` with the client's defaults: its tracker, region partition and
priors, so every request's priors come from the device's own transfer) runs over whole sequences
and sends every ``interval``-th frame; each reply is applied before the next frame. Per sequence,
two runs:

* ``vanilla``: the server's ``BatchInference`` over the stock Mask R-CNN;
* one per full-search setting (``--every`` K, ``--min-coverage``): ``BatchInference`` over the
  accelerated Mask R-CNN with that ``FullSearchPolicy``; on every request the stock model also
  runs on the same request (which goes first alternates), as the reference for its masks and
  its time.

Figures per run: ``agreement``, the mean IoU of the reference's detections matched one-to-one
within class by the served ones (unmatched: 0; ``edgeis.scoring.agreement``), over all
requests and over those searched in their regions only; ``model_time_ratio``, the served model's
total time over the reference's on the same requests; ``found_within_two``, of the ground-truth
objects that come into view after the first result (while the device sends priors), the share
matched at IoU >= FOUND_IOU in either of the first two results on frames at or after the one they
came into view in (among those visible there), and ``reference_found_within_two``, the same share
for the reference's results on the same requests (the paired comparison: the vanilla run's
device, served other masks, encodes its frames a little differently); and the full searches by
reason.
"""

from __future__ import annotations

import argparse
import json
import statistics
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from edgeis.client.config import ClientConfig
from edgeis.client.pipeline import DevicePipeline, FixedCost
from edgeis.datasets import FrameSource, GroundTruth, open_source
from edgeis.masks import rings_to_mask
from edgeis.protocol import InferReply, InferRequest
from edgeis.scoring import (
    DEFAULT_MIN_VISIBLE_PX,
    Prediction,
    agreement,
    match_instances,
)
from edgeis.server.inference import BatchInference, InferenceResult, infer_reply
from edgeis.server.search import REASONS, FullSearchConfig, FullSearchPolicy

if TYPE_CHECKING:
    from edgeis.server.segmenters.maskrcnn import MaskRCNNSegmenter

FOUND_IOU = 0.5
RESULTS_COUNTED = 2
VANILLA = "vanilla"


@dataclass
class RunResult:
    """One run over one sequence (see the module docstring); ms are model times."""

    name: str
    sequence: str
    requests: int = 0
    model_ms: float = 0.0
    reference_ms: float = 0.0
    agreement: list[float] = field(default_factory=list)
    agreement_regions: list[float] = field(default_factory=list)
    appeared: int = 0
    found: int = 0
    reference_found: int = 0
    full_search: Counter[str] = field(default_factory=Counter)

    def summary(self) -> dict[str, object]:
        return {
            "name": self.name,
            "sequence": self.sequence,
            "requests": self.requests,
            "model_ms": self.model_ms,
            "reference_ms": self.reference_ms,
            "model_time_ratio": self.model_ms / self.reference_ms if self.reference_ms else 1.0,
            "agreement": _mean(self.agreement),
            "agreement_regions_only": _mean(self.agreement_regions),
            "appeared": self.appeared,
            "found_within_two": self.found / self.appeared if self.appeared else float("nan"),
            "reference_found_within_two": (
                self.reference_found / self.appeared if self.appeared else float("nan")
            ),
            "full_search": {reason: self.full_search[reason] for reason in REASONS},
        }


def _mean(values: Sequence[float]) -> float:
    return statistics.fmean(values) if values else float("nan")


def predictions(result: InferenceResult, shape: tuple[int, int]) -> list[Prediction]:
    """The reply's instances as (H, W) bool masks, as the device rasterises them."""
    return [
        Prediction(i.class_id, rings_to_mask(i.rings, shape[0], shape[1])) for i in result.instances
    ]


class Appearances:
    """Tracks when each ground-truth object comes into view and whether the next
    RESULTS_COUNTED results find it."""

    def __init__(self) -> None:
        self.seen: set[int] = set()
        self.waiting: dict[int, int] = {}  # object id -> results still to come
        self.appeared = 0
        self.found = 0

    def frame(self, truth: GroundTruth, counting: bool) -> None:
        """A frame was shown; objects first visible on it start waiting when ``counting``."""
        for k in truth.visible_ids(DEFAULT_MIN_VISIBLE_PX):
            if k not in self.seen:
                self.seen.add(k)
                if counting:
                    self.waiting[k] = RESULTS_COUNTED
                    self.appeared += 1

    def result(self, truth: GroundTruth, found: Sequence[Prediction]) -> None:
        """A result on a frame whose ground truth is ``truth``."""
        score = match_instances(found, truth)
        for k in list(self.waiting):
            if score.ious.get(k, 0.0) >= FOUND_IOU:
                self.found += 1
                del self.waiting[k]
            elif k in score.ious:  # visible and not found: one chance fewer
                self.waiting[k] -= 1
                if self.waiting[k] == 0:
                    del self.waiting[k]


def run_sequence(
    source: FrameSource,
    name: str,
    served: BatchInference,
    reference: BatchInference | None,
    *,
    interval: int,
) -> RunResult:
    """One device over all of ``source``, served by ``served`` (``reference``: the stock model
    run beside it on every request, None for the vanilla run itself)."""
    pipeline = DevicePipeline.from_config(
        ClientConfig(), fps=source.fps, source_ref=source.ref,
        intrinsics=source.intrinsics, cost=FixedCost(),
    )  # fmt: skip
    run = RunResult(name=name, sequence=source.ref)
    appearances = Appearances()
    reference_appearances = Appearances()
    for index in range(len(source)):
        frame = source.frame(index)
        step = pipeline.process(frame)
        assert frame.truth is not None, "accel-eval needs ground truth"
        appearances.frame(frame.truth, counting=pipeline.has_result)
        reference_appearances.frame(frame.truth, counting=pipeline.has_result)
        if index % interval:
            continue
        pipeline.begin_offload()
        # Frames go at the captured size: the runs compare model variants on the same input.
        request = pipeline.encode(step, capture_time_s=frame.time_s, now_s=frame.time_s).request
        result, baseline = _serve(served, reference, request, first=run.requests % 2 == 0)
        shape = frame.image.shape[:2]
        found = predictions(result, shape)
        run.requests += 1
        run.model_ms += result.model_ms
        if result.full_search is not None:
            run.full_search[result.full_search] += 1
        if baseline is not None:
            run.reference_ms += baseline.model_ms
            reference_found = predictions(baseline, shape)
            reference_appearances.result(frame.truth, reference_found)
            agreeing = agreement(reference_found, found)
            run.agreement += agreeing
            if result.full_search is None:
                run.agreement_regions += agreeing
        else:
            run.reference_ms += result.model_ms
            reference_appearances.result(frame.truth, found)
        appearances.result(frame.truth, found)
        pipeline.accept_reply(step, _reply(request, result), request)
        pipeline.end_offload()
    run.appeared, run.found = appearances.appeared, appearances.found
    run.reference_found = reference_appearances.found
    return run


def _serve(
    served: BatchInference, reference: BatchInference | None, request: InferRequest, first: bool
) -> tuple[InferenceResult, InferenceResult | None]:
    if reference is None:
        return _one(served, request), None
    if first:
        result = _one(served, request)
        return result, _one(reference, request)
    baseline = _one(reference, request)
    return _one(served, request), baseline


def _one(inference: BatchInference, request: InferRequest) -> InferenceResult:
    (outcome,) = inference([request])
    if not isinstance(outcome, InferenceResult):
        raise RuntimeError(f"frame {request.frame_id} was not served: {outcome.detail}")
    return outcome


def _reply(request: InferRequest, result: InferenceResult) -> InferReply:
    return infer_reply(request, result, server_id="accel-eval")


def build_segmenters(args: argparse.Namespace) -> tuple[MaskRCNNSegmenter, MaskRCNNSegmenter]:
    """(stock, accelerated) Mask R-CNN segmenters as the server builds them."""
    from edgeis.server.config import SegmenterConfig
    from edgeis.server.segmenters import build_segmenter
    from edgeis.server.segmenters.maskrcnn import MaskRCNNSegmenter

    weights = Path(args.weights) if args.weights else None
    built = []
    for accelerate in (False, True):
        segmenter = build_segmenter(
            SegmenterConfig(weights=weights, torch_threads=args.threads, accelerate=accelerate)
        )
        assert isinstance(segmenter, MaskRCNNSegmenter)  # SegmenterConfig's default name
        built.append(segmenter)
    return built[0], built[1]


def accel_eval(args: argparse.Namespace) -> int:
    """Run the evaluation, print a line per run and the totals, write the JSON; 0 on success."""
    stock, accelerated = build_segmenters(args)
    settings = [FullSearchConfig(every=k, min_coverage=args.min_coverage) for k in args.every]
    runs: list[RunResult] = []
    for spec in args.sources:
        source = open_source(spec)
        plain = BatchInference(stock, contour_epsilon_px=1.0)
        runs.append(run_sequence(source, VANILLA, plain, None, interval=args.interval))
        for setting in settings:
            served = BatchInference(
                accelerated, contour_epsilon_px=1.0, full_search=FullSearchPolicy(setting)
            )
            name = f"every={setting.every} min_coverage={setting.min_coverage}"
            runs.append(run_sequence(source, name, served, plain, interval=args.interval))
        for run in runs[-1 - len(settings) :]:
            print(_line(run.summary()))
    names = dict.fromkeys(r.name for r in runs)
    totals = [_total([r for r in runs if r.name == name]) for name in names]
    for total in totals:
        print("all:", _line(total))
    if args.json:
        document = {
            "runs": [r.summary() for r in runs],
            "totals": totals,
            "interval": args.interval,
            "sources": list(args.sources),
            "threads": args.threads,
            "backbone_bf16": accelerated.backbone_bf16,
        }
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(document, indent=2) + "\n")
    return 0


def _total(runs: Sequence[RunResult]) -> dict[str, object]:
    merged = RunResult(name=runs[0].name, sequence="all")
    for run in runs:
        merged.requests += run.requests
        merged.model_ms += run.model_ms
        merged.reference_ms += run.reference_ms
        merged.agreement += run.agreement
        merged.agreement_regions += run.agreement_regions
        merged.appeared += run.appeared
        merged.found += run.found
        merged.reference_found += run.reference_found
        merged.full_search.update(run.full_search)
    return merged.summary()


def _line(summary: dict[str, object]) -> str:
    return (
        f"{summary['name']:>28} {summary['sequence']}: {summary['requests']} requests, "
        f"model time {summary['model_time_ratio']:.3f} x, agreement {summary['agreement']:.4f} "
        f"(regions only {summary['agreement_regions_only']:.4f}), found within two "
        f"{summary['found_within_two']:.3f} of {summary['appeared']} (the reference's on the "
        f"same requests {summary['reference_found_within_two']:.3f}), full searches "
        f"{summary['full_search']}"
    )


def _integers(text: str) -> list[int]:
    try:
        return [int(k) for k in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected integers separated by commas, got {text!r}"
        ) from None


def add_accel_eval_arguments(parser: argparse.ArgumentParser) -> None:
    """``edgeis accel-eval`` flags."""
    parser.add_argument(
        "--sources", nargs="+", default=["synthetic:medium:seed=7:frames=300"],
        help="sequences with ground truth, each run in full",
    )  # fmt: skip
    parser.add_argument("--weights", default="", help="checkpoint (default: the bundled model)")
    parser.add_argument(
        "--every", type=_integers, default=[FullSearchConfig().every],
        help="full search at least every K-th request: K values, comma-separated (0: never)",
    )  # fmt: skip
    parser.add_argument(
        "--min-coverage", type=float, default=FullSearchConfig().min_coverage,
        help="full search when the regions cover less of the frame",
    )  # fmt: skip
    parser.add_argument("--interval", type=int, default=5, help="the device sends every N-th frame")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    parser.add_argument("--json", default="", help="write the results to this file (JSON)")
