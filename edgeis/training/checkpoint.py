"""Training state on disk (atomic, resumable) and the segmenter checkpoint exported from it.

Training state: ``{"format": TRAIN_FORMAT, "step": int, "model": state dict, "optimizer": state
dict, "torch_rng": tensor, "history": [...], "arch": str, "class_names": [...], "min_size": int,
"max_size": int}``. The exported checkpoint is ``edgeis.server.segmenters.maskrcnn``'s
``CHECKPOINT_FORMAT`` with floating-point tensors stored as fp16 (loading converts them back).
Its ``min_size`` / ``max_size`` are the resize the server applies; the training resize by
default, replaced by the one validation picked (``python -m edgeis.training.tune --sizes``)
with ``python -m edgeis.training.checkpoint --weights IN --out OUT --min-size N``.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch

from edgeis.server.models.resize import MIN_RESIZE_PX, scaled_long_side
from edgeis.server.segmenters.maskrcnn import CHECKPOINT_FORMAT, read_checkpoint

TRAIN_FORMAT = "edgeis-train/1"


def atomic_save(obj: Any, path: Path) -> None:
    """torch.save to a temporary file beside ``path``, then rename it over ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            torch.save(obj, handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def load_training_state(path: Path) -> dict[str, Any]:
    """The training state saved at ``path``; ValueError when it is not one."""
    blob = torch.load(path, map_location="cpu", weights_only=True)  # tensors and plain data
    if not isinstance(blob, dict) or blob.get("format") != TRAIN_FORMAT:
        raise ValueError(f"{path} is not an edgeIS training state ({TRAIN_FORMAT})")
    return blob


def half_state_dict(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """``state`` with floating-point tensors as fp16 (integer buffers unchanged)."""
    return {k: v.half() if v.is_floating_point() else v for k, v in state.items()}


def export_segmenter_checkpoint(
    model: torch.nn.Module,
    path: Path,
    *,
    arch: str,
    class_names: Sequence[str],
    min_size: int,
    max_size: int,
) -> int:
    """Write ``model``'s weights as a segmenter checkpoint (fp16) at ``path``; returns bytes."""
    blob = {
        "format": CHECKPOINT_FORMAT,
        "arch": arch,
        "class_names": list(class_names),
        "min_size": min_size,
        "max_size": max_size,
        "state_dict": half_state_dict(model.state_dict()),
    }
    atomic_save(blob, path)
    return path.stat().st_size


def with_resize(source: Path, out: Path, min_size: int, max_size: int) -> int:
    """Write the edgeIS segmenter checkpoint ``source`` to ``out`` with the server's resize
    replaced (short side ``min_size``, long side at most ``max_size`` pixels); returns bytes.
    Raises ValueError when ``source`` is not an edgeIS checkpoint."""
    blob = torch.load(source, map_location="cpu", weights_only=True)
    if not isinstance(blob, dict) or blob.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{source} is not an edgeIS checkpoint ({CHECKPOINT_FORMAT})")
    blob.update(min_size=min_size, max_size=max_size)
    atomic_save(blob, out)
    return out.stat().st_size


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m edgeis.training.checkpoint --weights IN --out OUT --min-size N [--max-size
    N]``: the checkpoint with the resize the server should apply (the long side limit scaled
    with the short side unless given)."""
    parser = argparse.ArgumentParser(prog="python -m edgeis.training.checkpoint")
    parser.add_argument("--weights", type=Path, required=True, help="edgeIS checkpoint")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--min-size", type=int, required=True, help="short side, pixels")
    parser.add_argument("--max-size", type=int, help="long side limit, pixels")
    args = parser.parse_args(argv)
    checkpoint = read_checkpoint(args.weights, None)
    max_size = args.max_size or scaled_long_side(
        checkpoint.min_size, checkpoint.max_size, args.min_size
    )
    if not MIN_RESIZE_PX <= args.min_size <= max_size:
        raise SystemExit(f"--min-size {args.min_size}: give {MIN_RESIZE_PX}..{max_size} pixels")
    size = with_resize(args.weights, args.out, args.min_size, max_size)
    print(f"{args.out}: resize {args.min_size} / {max_size} px, {size} bytes")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
