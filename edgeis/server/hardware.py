"""What the server picks for the hardware it runs on: its batch limit and its backbone precision.

Batch limit: several frames in one model call pay where the hardware has parallelism to spare (a
GPU) and can lose where one frame already keeps it busy (a CPU with few cores). So at start-up
the server times its own model on the same frames served in batches of each candidate size
(``batch_candidates``: the powers of two up to ``ServerConfig.max_batch``, and max_batch
itself), round after round with the sizes interleaved, and keeps the size that serves the most
frames a second (the smaller one on a tie; ``choose_batch``). The frames are a rendered synthetic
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

CALIBRATION_FORMAT = "edgeis-batch-calibration/1"
CALIBRATION_SOURCE = "synthetic:medium:seed=7"
CALIBRATION_ROUNDS = 2
MEASURED, CACHED, CONFIGURED = "measured", "cached", "configured"

log = logging.getLogger("edgeis.server")


@dataclass(frozen=True)
class BatchChoice:
    """The batch limit and where it came from: MEASURED now, CACHED (measured before on this
    model, device and threads) or CONFIGURED (not measured: calibration off, or a segmenter
    without a model to time). frames_per_s: batch size -> frames a second (empty unless
    measured or cached); note: what went wrong keeping the figures, if anything."""

    batch: int
    source: str
    frames_per_s: Mapping[int, float]
    note: str = ""

    def describe(self) -> str:
        """One line for the start log."""
        figures = ", ".join(f"{b}: {fps:.2f}" for b, fps in sorted(self.frames_per_s.items()))
        details = [self.source, f"frames/s by batch size {figures}" if figures else "", self.note]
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


def choose_batch(frames_per_s: Mapping[int, float]) -> int:
    """The batch size with the most frames a second; the smaller one on a tie."""
    if not frames_per_s:
        raise ValueError("no batch size was measured")
    return max(sorted(frames_per_s), key=lambda b: (frames_per_s[b], -b))


def measure_batches(
    run: Callable[[Sequence[int]], object],
    frames: int,
    sizes: Sequence[int],
    rounds: int = CALIBRATION_ROUNDS,
    clock: Callable[[], float] = time.perf_counter,
) -> dict[int, float]:
    """Frames a second at each batch size: ``run(indices)`` makes one model call on those of
    ``frames`` frames; each round serves all of them at every size (one warm-up call of each size
    first); the median round counts."""
    if frames < max(sizes):
        raise ValueError(f"{frames} frames cannot fill a batch of {max(sizes)}")
    for size in sizes:
        run(range(size))
    seconds: dict[int, list[float]] = {size: [] for size in sizes}
    for _ in range(rounds):
        for size in sizes:
            start = clock()
            for first in range(0, frames, size):
                run(range(first, min(first + size, frames)))
            seconds[size].append(clock() - start)
    return {size: frames / statistics.median(seconds[size]) for size in sizes}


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


def read_cached(path: Path, key: str) -> dict[int, float] | None:
    """The figures stored under ``key`` in ``path``; None when the file or the key is absent.
    ValueError naming the file when it is not a calibration file."""
    if not path.is_file():
        return None
    try:
        document = json.loads(path.read_text())
        if document.get("format") != CALIBRATION_FORMAT:
            raise ValueError(f"format is {document.get('format')!r}, not {CALIBRATION_FORMAT!r}")
        entry = document["entries"].get(key)
        return None if entry is None else {int(b): float(v) for b, v in entry.items()}
    except (json.JSONDecodeError, AttributeError, KeyError, TypeError, ValueError) as error:
        raise ValueError(f"{path} is not a batch calibration file ({error}); remove it") from None


def store_cached(path: Path, key: str, frames_per_s: Mapping[int, float]) -> None:
    """Add (or replace) ``key``'s figures in ``path``, written whole through a temporary file."""
    entries = {}
    if path.is_file():
        read_cached(path, key)  # refuses a file that is not ours before it is overwritten
        entries = json.loads(path.read_text())["entries"]
    entries[key] = {str(b): v for b, v in sorted(frames_per_s.items())}
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_suffix(path.suffix + ".tmp")
    document = {"format": CALIBRATION_FORMAT, "entries": entries}
    temporary.write_text(json.dumps(document, indent=2) + "\n")
    temporary.replace(path)


def pick_batch(segmenter: Segmenter, config: ServerConfig) -> BatchChoice:
    """The batch limit ``config``'s server runs ``segmenter`` with (see the module docstring):
    measured, or read from ``config.calibration_file``; ``config.max_batch`` as configured when
    ``config.calibrate_batch`` is off or the segmenter is not a model (the oracle)."""
    if not config.calibrate_batch or segmenter.name != "maskrcnn":
        return BatchChoice(config.max_batch, CONFIGURED, {})
    import torch

    from edgeis.datasets import open_source
    from edgeis.server.segmenters.base import SegmentationTask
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
    source = open_source(f"{CALIBRATION_SOURCE}:frames={max(sizes) * 30}")
    tasks = [
        SegmentationTask(image=source.frame(i * 30).image, frame_id=i) for i in range(max(sizes))
    ]
    measured = measure_batches(
        lambda indices: segmenter.segment([tasks[i] for i in indices]), len(tasks), sizes
    )
    try:
        store_cached(path, key, measured)
    except OSError as error:
        note = f"not cached: {path}: {error.strerror}"
        return BatchChoice(choose_batch(measured), MEASURED, measured, note)
    return BatchChoice(choose_batch(measured), MEASURED, measured)
