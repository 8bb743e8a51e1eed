"""``edgeis bench encode``: bytes, encode/decode ms and IoU on decoded frames, per codec.

Rows: ``uncompressed`` (the reference the losses are taken from: raw BGR bytes, no coding),
``jpeg-q90`` (whole frame, the baseline), ``jpeg-q<low>`` (whole frame at the background's
quality), ``hevc-crf<crf>`` (whole frame at the high tiles' CRF), and the region-quality
candidates ``jpeg-lowpass``, ``jpeg-tiles``, ``webp-tiles``, ``hevc-roi`` (see
``edgeis.encoding.encoders``), and ``jpeg-tiles-model``: ``jpeg-tiles`` of the frame scaled to
the model's input size (what ``edgeis-client --send-size model`` sends), its result asked at
the captured size (GrabCut's scaled up to it). Each frame is partitioned from its
ground truth (objects' masks dilated by ``margin_px``; an object is dynamic when its
ground-truth pose moved since the previous frame, and always on sources without poses), as a
device with exact transfer would.
``bytes`` is the encoded ImagePayload message (region layout included where it travels),
``encode_ms`` / ``decode_ms`` the means per frame (decode through
``edgeis.encoding.decoders.decode_image``, the server's path). IoU: see
``edgeis.bench.encode_accuracy``; with ``--weights`` the synthetic rows use the model, DAVIS rows
always use GrabCut agreement (the model's classes are not DAVIS's).
``verdict`` checks the target: bytes <= 40 % of ``jpeg-q90``'s with a mean IoU loss <= 0.01
against it (the ``uncompressed`` row shows how far the model moves on any re-coding at all).
``replies`` gives the reply size for the 5 largest objects per contour tolerance.

JSON: ``{"codecs": [{"name", "bytes", "encode_ms", "decode_ms", "iou", ...}], ...}``.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from edgeis.bench.encode_accuracy import GrabCutAgreement, ModelAccuracy, Tally
from edgeis.datasets import FrameSource, GroundTruth, open_source
from edgeis.encoding.config import EncodingConfig
from edgeis.encoding.decoders import decode_image
from edgeis.encoding.encoders import FrameEncoder, build_encoder
from edgeis.encoding.partition import RegionObject, class_shares, partition_tiles
from edgeis.encoding.replies import prior_for, priors_bytes, reply_bytes, reply_for, ring_iou
from edgeis.masks import resized_mask
from edgeis.protocol import RegionLayout, encode_message, input_size

BASELINE = "jpeg-q90"
DEFAULT_SOURCE = "synthetic:medium:seed=7"
TARGET_BYTES_RATIO = 0.40
TARGET_IOU_LOSS = 0.01
REPLY_OBJECTS = 5
REPLY_EPSILONS_PX = (0.0, 0.5, 1.0, 2.0, 3.0)
MIN_OBJECT_PX = 64
MOVED_M = 1e-4  # ground-truth object translation (m) between frames that makes it dynamic
DEFAULT_DAVIS = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "davis2016"
DEFAULT_DAVIS_SEQUENCES = ("car-roundabout", "blackswan")
MODEL_SIZE_ROW = "jpeg-tiles-model"


@dataclass(frozen=True)
class Candidate:
    """A bench row: its name and encoder."""

    name: str
    encoder: FrameEncoder


def candidates(config: EncodingConfig) -> list[Candidate]:
    """The compared codecs, baseline first."""
    crf = config.hevc_crf
    return [
        Candidate(BASELINE, build_encoder("jpeg", quality=90)),
        Candidate(f"jpeg-q{config.low}", build_encoder("jpeg", quality=config.low)),
        Candidate(f"hevc-crf{crf}", build_encoder("hevc", config)),
        Candidate("jpeg-lowpass", build_encoder("jpeg-lowpass", config, quality=90)),
        Candidate("jpeg-tiles", build_encoder("jpeg-tiles", config)),
        Candidate("webp-tiles", build_encoder("webp-tiles", config)),
        Candidate("hevc-roi", build_encoder("hevc-roi", config)),
    ]


def _moved(truth: GroundTruth, previous: GroundTruth | None, instance_id: int) -> bool:
    if previous is None or instance_id not in truth.object_poses:
        return True
    before = previous.object_poses.get(instance_id)
    if before is None:
        return True
    now = truth.object_poses[instance_id]
    return bool(np.abs(now[:3, 3] - before[:3, 3]).max() > MOVED_M)


def truth_layout(
    truth: GroundTruth,
    previous: GroundTruth | None,
    config: EncodingConfig,
    size: tuple[int, int] | None = None,
) -> RegionLayout:
    """The region layout of a frame partitioned from its ground truth (module docstring), of
    the frame scaled to ``size`` (width, height) when given."""
    width, height = size if size is not None else truth.shape[::-1]
    objects = [
        RegionObject(
            mask=resized_mask(truth.mask(k), width, height), dynamic=_moved(truth, previous, k)
        )
        for k in truth.visible_ids(MIN_OBJECT_PX)
    ]
    tiles = partition_tiles(
        (height, width), objects, tile_size=config.tile_size, margin_px=config.margin_px
    )
    return RegionLayout(tile_size=config.tile_size, tiles=tiles)


Measure = ModelAccuracy | GrabCutAgreement


@dataclass
class Row:
    """Running totals of one codec on one source: the primary measure's tally and, when the
    primary is a model, the GrabCut agreement's as a second opinion."""

    name: str
    bytes: list[int] = field(default_factory=list)
    encode_ms: list[float] = field(default_factory=list)
    decode_ms: list[float] = field(default_factory=list)
    tally: Tally = field(default_factory=Tally)
    grabcut: Tally = field(default_factory=Tally)

    def result(self, measure: Measure, second: GrabCutAgreement | None) -> dict[str, Any]:
        out = {
            "name": self.name,
            "bytes": float(np.mean(self.bytes)),
            "encode_ms": float(np.mean(self.encode_ms)),
            "decode_ms": float(np.mean(self.decode_ms)),
            **measure.summary(self.tally),
        }
        if second is not None:
            out["iou_grabcut"] = second.summary(self.grabcut)["iou"]
        return out


def pick_frames(source: FrameSource, count: int) -> list[int]:
    """``count`` frame indices spread over the source (index >= 1, so a previous one exists)."""
    step = max(1, (len(source) - 1) // max(1, count))
    return [1 + i * step for i in range(count) if 1 + i * step < len(source)]


def bench_source(
    source: FrameSource,
    indices: Sequence[int],
    config: EncodingConfig,
    measure: Measure,
    second: GrabCutAgreement | None = None,
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Rows for ``source`` and the partition's statistics (tile shares, layout/priors bytes);
    ``second`` adds its IoU as ``iou_grabcut``."""
    rows = [Row("uncompressed"), *(Row(c.name) for c in candidates(config))]
    encoders = candidates(config)
    at_input = Row(MODEL_SIZE_ROW)
    tiles = next(c for c in encoders if c.name == "jpeg-tiles")  # its encoder, on the small frame
    shares, layout_sizes, prior_sizes = [], [], []
    for index in indices:
        frame = source.frame(index)
        if frame.truth is None:
            continue
        previous = source.frame(index - 1).truth
        layout = truth_layout(frame.truth, previous, config)
        shares.append(class_shares(layout.tiles))
        layout_sizes.append(len(encode_message(layout)))
        priors = [
            prior_for(
                k, frame.truth.classes.get(k, 0), frame.truth.mask(k), config.prior_epsilon_px
            )
            for k in frame.truth.visible_ids(MIN_OBJECT_PX)
        ]
        prior_sizes.append(priors_bytes([p for p in priors if p is not None]))
        reference = measure.reference(frame.image, frame.truth)
        seconds = second.reference(frame.image, frame.truth) if second is not None else []
        for row, candidate in zip(rows, [None, *encoders], strict=True):
            if candidate is None:  # the uncompressed reference
                row.bytes.append(frame.image.nbytes)
                row.encode_ms.append(0.0)
                row.decode_ms.append(0.0)
                decoded = frame.image
            else:
                decoded = _code(row, candidate, frame.image, layout)
            measure.score(row.tally, decoded, frame.truth, reference)
            if second is not None:
                second.score(row.grabcut, decoded, frame.truth, seconds)
        height, width = frame.image.shape[:2]
        size = input_size(width, height, *measure.input_sides)
        small = cv2.resize(frame.image, size, interpolation=cv2.INTER_LINEAR)  # as the device
        decoded = _code(at_input, tiles, small,
                        truth_layout(frame.truth, previous, config, size=size))  # fmt: skip
        measure.score(at_input.tally, decoded, frame.truth, reference, shape=(height, width))
        if second is not None:
            second.score(at_input.grabcut, decoded, frame.truth, seconds, shape=(height, width))
    rows.append(at_input)
    stats = {
        "tile_shares": {k: float(np.mean([s[k] for s in shares])) for k in shares[0]}
        if shares
        else {},
        "layout_bytes": float(np.mean(layout_sizes)) if layout_sizes else 0.0,
        "priors_bytes": float(np.mean(prior_sizes)) if prior_sizes else 0.0,
    }
    return [row.result(measure, second) for row in rows], stats


def _code(row: Row, candidate: Candidate, image: np.ndarray, layout: RegionLayout) -> np.ndarray:
    """Encode and decode ``image`` (through the server's decoder), recording bytes and ms."""
    started = time.perf_counter()
    payload = candidate.encoder.encode(image, layout)
    row.encode_ms.append((time.perf_counter() - started) * 1e3)
    row.bytes.append(len(encode_message(payload)))
    started = time.perf_counter()
    decoded = decode_image(payload)
    row.decode_ms.append((time.perf_counter() - started) * 1e3)
    return decoded


def reply_sizes(source: FrameSource, indices: Sequence[int]) -> list[dict[str, float]]:
    """Per contour tolerance: mean reply bytes for the 5 largest objects, and their ring IoU."""
    frames = [source.frame(i) for i in indices]
    out = []
    for epsilon in REPLY_EPSILONS_PX:
        sizes, ious, counts = [], [], []
        for frame in frames:
            truth = frame.truth
            if truth is None:
                continue
            counts_px = np.bincount(truth.instance_map.ravel())
            ids = sorted(truth.visible_ids(MIN_OBJECT_PX), key=lambda k: -counts_px[k])
            chosen = [(truth.classes.get(k, 1), truth.mask(k)) for k in ids[:REPLY_OBJECTS]]
            sizes.append(reply_bytes(reply_for(chosen, epsilon)))
            ious += [ring_iou(mask, epsilon) for _, mask in chosen]
            counts.append(len(chosen))
        out.append(
            {
                "epsilon_px": epsilon,
                "objects": float(np.mean(counts)) if counts else 0.0,
                "bytes": float(np.mean(sizes)) if sizes else 0.0,
                "ring_iou": float(np.mean(ious)) if ious else float("nan"),
            }
        )
    return out


def verdict(rows: Sequence[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Each row against the target: bytes ratio to the baseline (jpeg-q90) and mean IoU loss
    against it (``iou_loss``; the target's terms), and IoU loss against the uncompressed frame
    (``iou_loss_vs_uncompressed``: how far the baseline itself is from it shows the noise)."""
    by_name = {row["name"]: row for row in rows}
    base, reference = by_name[BASELINE], by_name["uncompressed"]
    out = {}
    for row in rows:
        if row["name"] == "uncompressed":
            continue
        ratio = row["bytes"] / base["bytes"]
        loss = base["iou"] - row["iou"]
        out[row["name"]] = {
            "bytes_ratio": ratio,
            "iou_loss": loss,
            "iou_loss_vs_uncompressed": reference["iou"] - row["iou"],
            "meets_target": bool(ratio <= TARGET_BYTES_RATIO and loss <= TARGET_IOU_LOSS),
        }
    return out


def _davis_specs(args: argparse.Namespace) -> list[str]:
    if args.davis == "none":
        return []
    if args.davis and not Path(args.davis).is_dir():
        raise ValueError(f"--davis {args.davis}: no such folder (give 'none' to bench without)")
    root = Path(args.davis) if args.davis else DEFAULT_DAVIS
    if not root.is_dir():  # the default data is optional: benched without it, and said so
        print(f"no DAVIS clips at {root}: synthetic sources only")
        return []
    return [f"davis:{root}:{seq}" for seq in args.davis_sequences.split(",") if seq]


def _print(label: str, rows: Sequence[dict[str, Any]], measure: str) -> None:
    print(f"\n{label}  (IoU: {measure})")
    print(
        f"{'codec':>14} {'bytes':>9} {'ratio':>6} {'enc ms':>7} {'dec ms':>7} {'IoU':>6} "
        f"{'paired':>6} {'grabcut':>7}"
    )
    base = next(r["bytes"] for r in rows if r["name"] == BASELINE)
    for r in rows:
        print(
            f"{r['name']:>14} {r['bytes']:9.0f} {r['bytes'] / base:6.2f} {r['encode_ms']:7.1f} "
            f"{r['decode_ms']:7.1f} {r['iou']:6.3f} {r['iou_vs_uncompressed']:6.3f} "
            f"{r.get('iou_grabcut', float('nan')):7.3f}"
        )


def _measure(args: argparse.Namespace) -> tuple[Measure, GrabCutAgreement | None]:
    """The primary IoU measure and the second opinion (GrabCut beside a model)."""
    grabcut = GrabCutAgreement()
    if not args.weights:
        return grabcut, None
    import torch

    torch.set_num_threads(args.threads)
    model = ModelAccuracy(Path(args.weights), device=args.device)
    return model, None if args.no_grabcut else grabcut


def _bench_all(
    args: argparse.Namespace, config: EncodingConfig
) -> tuple[list[dict[str, Any]], list[dict[str, float]]]:
    """One entry per source (the synthetic ones, then DAVIS), and the reply sizes."""
    measure, second = _measure(args)
    entries = []
    jobs = [(spec, args.frames, measure, second) for spec in args.source or [DEFAULT_SOURCE]]
    jobs += [(spec, args.davis_frames, GrabCutAgreement(), None) for spec in _davis_specs(args)]
    replies: list[dict[str, float]] = []
    for spec, frames, chosen, extra in jobs:
        source = open_source(spec)
        indices = pick_frames(source, frames)
        rows, stats = bench_source(source, indices, config, chosen, extra)
        entries.append({"source": source.ref, "frames": len(indices), "iou_measure": chosen.name,
                        "codecs": rows, "verdict": verdict(rows), **stats})  # fmt: skip
        _print(f"{source.ref}, {len(indices)} frames", rows, chosen.name)
        if not replies:
            replies = reply_sizes(source, indices)
    return entries, replies


def bench_encode(args: argparse.Namespace) -> int:
    """Run the benchmark, print the tables, write the JSON; 0 on success."""
    overrides = {k: v for k, v in _config_overrides(args).items() if v is not None}
    config = replace(EncodingConfig(), **overrides)
    entries, replies = _bench_all(args, config)
    primary = entries[0]
    print("\nreplies (5 largest objects):")
    for r in replies:
        print(
            f"  epsilon {r['epsilon_px']:.1f} px: {r['bytes']:6.0f} B, ring IoU {r['ring_iou']:.4f}"
        )
    for name, v in primary["verdict"].items():
        print(
            f"{name:>14}: {v['bytes_ratio']:.2f} x {BASELINE} bytes, IoU loss vs it "
            f"{v['iou_loss']:+.4f}"
            f" ({'meets' if v['meets_target'] else 'misses'} <= {TARGET_BYTES_RATIO:.0%}, "
            f"<= {TARGET_IOU_LOSS})"
        )
    result = {
        "codecs": primary["codecs"],
        "source": primary["source"],
        "frames": primary["frames"],
        "iou_measure": primary["iou_measure"],
        "weights": str(args.weights) if args.weights else None,
        "baseline": BASELINE,
        "targets": {"bytes_ratio": TARGET_BYTES_RATIO, "iou_loss": TARGET_IOU_LOSS},
        "verdict": primary["verdict"],
        "sources": entries,
        "replies": replies,
        "encoding": dict(config.__dict__),
        "device": f"cpu {platform.processor() or platform.machine()}, torch threads {args.threads}",
    }
    if args.json:
        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(_finite(result), indent=2, allow_nan=False) + "\n")
    return 0


def _finite(value: Any) -> Any:
    """``value`` with every NaN float (a measure with no samples) replaced by None."""
    if isinstance(value, float) and value != value:
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def _config_overrides(args: argparse.Namespace) -> dict[str, Any]:
    return {
        "tile_size": args.tile_size,
        "margin_px": args.margin,
        "high": args.high,
        "medium": args.medium,
        "low": args.low,
        "low_scale": args.low_scale,
        "hevc_crf": args.crf,
    }


def add_encode_arguments(parser: argparse.ArgumentParser) -> None:
    """``edgeis bench encode`` flags."""
    parser.add_argument("--json", default="", help="write the results to this file")
    parser.add_argument(
        "--source",
        action="append",
        help=f"held-out scene (repeatable; the first gives 'codecs'; default {DEFAULT_SOURCE})",
    )
    parser.add_argument("--frames", type=int, default=20, help="frames of --source")
    parser.add_argument(
        "--weights", default="", help="Mask R-CNN checkpoint (default: GrabCut agreement)"
    )
    parser.add_argument("--device", default="cpu", help="torch device of the model")
    parser.add_argument(
        "--no-grabcut", action="store_true", help="with --weights, skip the GrabCut column"
    )
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument(
        "--davis",
        default="",
        help="DAVIS 2016 root, or 'none' to bench without (default: shared/data/davis2016 "
        "beside the checkout, when it is there)",
    )
    parser.add_argument(
        "--davis-sequences",
        default=",".join(DEFAULT_DAVIS_SEQUENCES),
        help="comma-separated DAVIS sequences",
    )
    parser.add_argument("--davis-frames", type=int, default=5, help="frames per DAVIS sequence")
    parser.add_argument("--tile-size", type=int, help="tile side, px")
    parser.add_argument("--margin", type=int, help="mask dilation before classing tiles, px")
    parser.add_argument("--high", type=int, help="quality of dynamic/new tiles (1..100)")
    parser.add_argument("--medium", type=int, help="quality of static-object tiles")
    parser.add_argument("--low", type=int, help="quality of background tiles")
    parser.add_argument("--low-scale", type=int, help="background resolution divisor (1, 2)")
    parser.add_argument("--crf", type=int, help="libx265 CRF of the high tiles")
