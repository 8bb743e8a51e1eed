"""What the server picks for the hardware it runs on: its batch limit and its backbone precision.

Batch limit: several frames in one model call pay where the hardware has parallelism to spare (a
GPU) and can lose where one frame already keeps it busy (a CPU with few cores). So at start-up
the server times its own model on the same frames served in batches of each candidate size
(``batch_candidates``: the powers of two up to ``ServerConfig.max_batch``, and max_batch
itself), round after round with the sizes interleaved (``measure_batches``). Each size's
throughput is taken against single calls in the same round (``BatchTimes.against_single``):
the machine's speed drifts between rounds (other processes, clock boosts) far more than the
sizes differ, and a ratio within one round cancels the drift. The server keeps the smallest
size within ``BATCH_MARGIN`` of the best ratio (``choose_batch``): a larger batch makes a
request wait for the others' frames, so it has to pay by more than the measurement's noise,
and sizes that tie do not flip from one start to the next. The frames are a rendered synthetic
scene, searched whole (no priors). The figures are cached in a JSON file keyed by the model, the
device, the threads and the candidates (``calibration_key``), so a restart reads them instead of
measuring again.

Precision: the backbone runs in bfloat16 by default only where the hardware has bfloat16
arithmetic (``native_bfloat16``: AMX or AVX512-BF16 on a CPU, compute capability 8.0 or newer
on CUDA); elsewhere bfloat16 is converted in software and is slower.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import statistics
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from edgeis.provenance import cpu_model

if TYPE_CHECKING:
    from edgeis.server.config import ServerConfig
    from edgeis.server.segmenters import Segmenter

CALIBRATION_FORMAT = "edgeis-batch-calibration/2"
STALE_FORMATS = ("edgeis-batch-calibration/1",)  # read as absent: measured again, replaced
CALIBRATION_SOURCE = "synthetic:medium:seed=7"
CALIBRATION_ROUNDS = 6
BATCH_MARGIN = 0.05
MEASURED, CACHED, CONFIGURED = "measured", "cached", "configured"

log = logging.getLogger("edgeis.server")


@dataclass(frozen=True)
class BatchTimes:
    """What the calibration measured: by batch size, the frames a second of each round (the
    sizes interleaved within every round, so round ``r`` of every size ran under the same
    conditions)."""

    rounds: Mapping[int, Sequence[float]]

    def __post_init__(self) -> None:
        counts = {len(values) for values in self.rounds.values()}
        if not self.rounds or len(counts) != 1 or 0 in counts:
            raise ValueError("batch timings need the same number (>= 1) of rounds at every size")
        if any(size < 1 or not all(v > 0 for v in values) for size, values in self.rounds.items()):
            raise ValueError("batch timings need sizes >= 1 and frames a second > 0")

    def frames_per_s(self) -> dict[int, float]:
        """The median round's frames a second, by batch size."""
        return {size: statistics.median(values) for size, values in sorted(self.rounds.items())}

    def against_single(self) -> dict[int, float]:
        """By batch size, the median over rounds of its frames a second over the smallest
        size's in the same round."""
        base = self.rounds[min(self.rounds)]
        return {
            size: statistics.median(v / b for v, b in zip(values, base, strict=True))
            for size, values in sorted(self.rounds.items())
        }


@dataclass(frozen=True)
class BatchChoice:
    """The batch limit and where it came from: MEASURED now, CACHED (measured before on this
    model, device and threads) or CONFIGURED (not measured: calibration off, or a segmenter
    without a model to time). times: what was measured (None when configured); note: what went
    wrong keeping the figures, if anything."""

    batch: int
    source: str
    times: BatchTimes | None = None
    note: str = ""

    @property
    def frames_per_s(self) -> dict[int, float]:
        """Batch size -> frames a second (the median round); empty when not measured."""
        return self.times.frames_per_s() if self.times else {}

    def describe(self) -> str:
        """One line for the start log."""
        details = [self.source]
        if self.times:
            ratios = self.times.against_single()
            figures = ", ".join(
                f"{b}: {fps:.2f} ({ratios[b]:.2f} x)" for b, fps in self.frames_per_s.items()
            )
            rounds = len(next(iter(self.times.rounds.values())))
            details.append(f"frames/s by batch size {figures}, median of {rounds} rounds; "
                           f"a larger batch must serve {BATCH_MARGIN:.0%} more")  # fmt: skip
        details.append(self.note)
        return f"batch limit {self.batch} ({'; '.join(d for d in details if d)})"


def batch_candidates(max_batch: int) -> tuple[int, ...]:
    """Batch sizes worth timing under ``max_batch``: 1, 2, 4, ... and max_batch itself."""
    if max_batch < 1:
        raise ValueError(f"max_batch must be >= 1, got {max_batch}")
    sizes = {max_batch}
    size = 1
    while size < max_batch:
        sizes.add(size)
        size *= 2
    return tuple(sorted(sizes))


def choose_batch(times: BatchTimes, margin: float = BATCH_MARGIN) -> int:
    """The smallest batch size whose throughput against single calls is within ``margin`` of
    the best size's (see the module docstring)."""
    ratios = times.against_single()
    best = max(ratios.values())
    return min(size for size, ratio in ratios.items() if ratio * (1.0 + margin) >= best)


def measure_batches(
    run: Callable[[Sequence[int]], object],
    frames: int,
    sizes: Sequence[int],
    rounds: int = CALIBRATION_ROUNDS,
    clock: Callable[[], float] = time.perf_counter,
) -> BatchTimes:
    """Frames a second at each batch size in each round: ``run(indices)`` makes one model call
    on those of ``frames`` frames; each round serves all of them at every size in turn (one
    warm-up call of each size first)."""
    if frames < max(sizes):
        raise ValueError(f"{frames} frames cannot fill a batch of {max(sizes)}")
    if rounds < 1:
        raise ValueError(f"rounds must be >= 1, got {rounds}")
    for size in sizes:
        run(range(size))
    measured: dict[int, list[float]] = {size: [] for size in sizes}
    for _ in range(rounds):
        for size in sizes:
            start = clock()
            for first in range(0, frames, size):
                run(range(first, min(first + size, frames)))
            measured[size].append(frames / (clock() - start))
    return BatchTimes({size: tuple(values) for size, values in measured.items()})


def native_bfloat16(device: str) -> bool:
    """Whether ``device`` (a torch device string) has bfloat16 arithmetic in hardware."""
    import torch

    kind = torch.device(device).type
    if kind == "cuda":
        return torch.cuda.is_available() and torch.cuda.get_device_capability(device) >= (8, 0)
    if kind == "cpu":
        return bool(torch.cpu._is_amx_tile_supported() or torch.cpu._is_avx512_bf16_supported())
    return False


def calibration_key(parts: Mapping[str, object], weights: Path | None) -> str:
    """A cache key of the model and hardware ``parts`` (name -> value) and the weights' bytes."""
    digest = hashlib.sha256(weights.read_bytes()).hexdigest()[:16] if weights else "none"
    fields = {**parts, "weights_sha256": digest}
    return ";".join(f"{name}={fields[name]}" for name in sorted(fields))


def default_calibration_file() -> Path:
    """$XDG_CACHE_HOME/edgeis/batch-calibration.json (~/.cache when unset)."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "edgeis" / "batch-calibration.json"


def read_cached(path: Path, key: str) -> BatchTimes | None:
    """The timings stored under ``key`` in ``path``; None when the file or the key is absent, or
    the file is of an older format (measured again, then replaced). ValueError naming the file
    when it is not a calibration file."""
    if not path.is_file():
        return None
    try:
        document = json.loads(path.read_text())
        if document.get("format") in STALE_FORMATS:
            return None
        if document.get("format") != CALIBRATION_FORMAT:
            raise ValueError(f"format is {document.get('format')!r}, not {CALIBRATION_FORMAT!r}")
        entry = document["entries"].get(key)
        if entry is None:
            return None
        return BatchTimes({int(b): tuple(map(float, v)) for b, v in entry["rounds"].items()})
    except (json.JSONDecodeError, AttributeError, KeyError, TypeError, ValueError) as error:
        raise ValueError(f"{path} is not a batch calibration file ({error}); remove it") from None


def store_cached(path: Path, key: str, times: BatchTimes) -> None:
    """Add (or replace) ``key``'s timings in ``path``, written whole through a temporary file;
    a file of an older format is replaced whole."""
    entries = {}
    if path.is_file():
        read_cached(path, key)  # refuses a file that is not ours before it is overwritten
        document = json.loads(path.read_text())
        if document["format"] == CALIBRATION_FORMAT:
            entries = document["entries"]
    entries[key] = {"rounds": {str(b): list(v) for b, v in sorted(times.rounds.items())}}
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_suffix(path.suffix + ".tmp")
    document = {"format": CALIBRATION_FORMAT, "entries": entries}
    temporary.write_text(json.dumps(document, indent=2) + "\n")
    temporary.replace(path)


def calibration_run(segmenter: Segmenter, frames: int) -> Callable[[Sequence[int]], object]:
    """One model call of ``segmenter`` on the chosen ones of ``frames`` calibration frames (a
    second apart in ``CALIBRATION_SOURCE``), as ``measure_batches`` takes it."""
    from edgeis.datasets import open_source
    from edgeis.server.segmenters.base import SegmentationTask

    source = open_source(f"{CALIBRATION_SOURCE}:frames={frames * 30}")
    tasks = [SegmentationTask(image=source.frame(i * 30).image, frame_id=i) for i in range(frames)]
    return lambda indices: segmenter.segment([tasks[i] for i in indices])


def pick_batch(segmenter: Segmenter, config: ServerConfig) -> BatchChoice:
    """The batch limit ``config``'s server runs ``segmenter`` with (see the module docstring):
    measured, or read from ``config.calibration_file``; ``config.max_batch`` as configured when
    ``config.calibrate_batch`` is off or the segmenter is not a model (the oracle)."""
    if not config.calibrate_batch or segmenter.name != "maskrcnn":
        return BatchChoice(config.max_batch, CONFIGURED)
    import torch

    from edgeis.server.segmenters.maskrcnn import default_weights_path

    sizes = batch_candidates(config.max_batch)
    seg = config.segmenter
    weights = seg.weights if seg.weights is not None else default_weights_path()
    parts = {
        "model": f"{segmenter.name}/{getattr(segmenter, 'arch', '')}",
        "device": seg.device if seg.device != "cpu" else f"cpu/{cpu_model()}",
        "threads": torch.get_num_threads(),
        "precision": "fp16" if seg.half else "bf16-backbone" if seg.backbone_bf16 else "fp32",
        "resize": f"{seg.min_size}/{seg.max_size}",
        "accelerate": seg.accelerate,
        "sizes": ",".join(map(str, sizes)),
        "torch": torch.__version__,
    }
    key = calibration_key(parts, weights)
    path = config.calibration_file or default_calibration_file()
    cached = read_cached(path, key)
    if cached is not None:
        return BatchChoice(choose_batch(cached), CACHED, cached)
    log.info("timing the model in batches of %s frames to choose the batch limit (cached in %s)",
             ", ".join(map(str, sizes)), path)  # fmt: skip
    measured = measure_batches(calibration_run(segmenter, max(sizes)), max(sizes), sizes)
    try:
        store_cached(path, key, measured)
    except OSError as error:
        note = f"not cached: {path}: {error.strerror}"
        return BatchChoice(choose_batch(measured), MEASURED, measured, note)
    return BatchChoice(choose_batch(measured), MEASURED, measured)
