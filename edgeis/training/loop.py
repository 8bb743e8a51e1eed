"""The training loop behind ``edgeis train``: fixed seed, AdamW with warmup and cosine decay,
periodic atomic checkpoints and held-out scores, exact resumption.

Files under the output folder:
``state.pt`` (latest training state, what ``--resume`` reads), ``model.pt`` (latest weights as a
segmenter checkpoint, fp16), ``best.pt`` (the weights with the best held-out mean IoU so far),
``log.jsonl`` (one JSON object per logged step or evaluation).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from edgeis.datasets.synthetic import CLASS_NAMES
from edgeis.server.models.resize import MIN_RESIZE_PX, scaled_long_side
from edgeis.server.segmenters.maskrcnn import build_maskrcnn, load_state
from edgeis.training.checkpoint import (
    TRAIN_FORMAT,
    atomic_save,
    export_segmenter_checkpoint,
    load_training_state,
)
from edgeis.training.data import DataConfig, SceneCache, training_batch
from edgeis.training.evaluate import held_out_score


@dataclass(frozen=True, kw_only=True)
class TrainConfig:
    """What one training run does. Times in steps; lr per AdamW step.

    steps: stop after this step. schedule_steps: length of the cosine decay (kept apart from
    ``steps`` so a resumed run with a larger ``steps`` keeps its schedule). warmup: linear warmup
    steps. lr_floor: final lr as a share of lr. clip: gradient norm clip. min_size / max_size:
    the resize (short side, long side limit; pixels) the model is evaluated and exported at.
    train_sizes: short sides drawn per training image (torchvision's multi-scale training, the
    long side limit scaled to the largest); empty: min_size alone.
    """

    seed: int = 0
    steps: int = 12000
    schedule_steps: int = 12000
    arch: str = "compact-fpn"
    min_size: int = 256
    max_size: int = 342
    train_sizes: tuple[int, ...] = ()
    lr: float = 1e-3
    weight_decay: float = 1e-4
    warmup: int = 500
    lr_floor: float = 0.05
    clip: float = 10.0
    threads: int = 1
    log_every: int = 20
    checkpoint_every: int = 200
    eval_every: int = 1000
    eval_at_end: bool = True
    data: DataConfig = field(default_factory=DataConfig)

    def __post_init__(self) -> None:
        for name in ("steps", "schedule_steps", "log_every", "checkpoint_every", "eval_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.warmup < 0 or self.lr <= 0 or not 0.0 <= self.lr_floor <= 1.0:
            raise ValueError(
                f"need warmup >= 0, lr > 0 and lr_floor in 0..1; got {self.warmup}, {self.lr}, "
                f"{self.lr_floor}"
            )


def learning_rate(step: int, config: TrainConfig) -> float:
    """lr at ``step`` (0-based): linear warmup, then cosine from lr to lr * lr_floor."""
    if step < config.warmup:
        return config.lr * (0.001 + 0.999 * step / config.warmup)
    progress = min(1.0, (step - config.warmup) / max(1, config.schedule_steps - config.warmup))
    cosine = 0.5 * (1.0 + math.cos(math.pi * progress))
    return config.lr * (config.lr_floor + (1.0 - config.lr_floor) * cosine)


def training_resize(config: TrainConfig) -> tuple[tuple[int, ...], int]:
    """(short sides, long side limit) the model trains at, in pixels: ``train_sizes`` (one
    drawn per image) with the long side limit scaled to the largest, or ``min_size`` alone."""
    if not config.train_sizes:
        return (config.min_size,), config.max_size
    largest = max(config.train_sizes)
    return tuple(config.train_sizes), scaled_long_side(config.min_size, config.max_size, largest)


@contextmanager
def serving_resize(model: torch.nn.Module, config: TrainConfig) -> Iterator[None]:
    """Inside: ``model`` resizes as it is evaluated and served (``min_size`` / ``max_size``);
    its training resize is restored on the way out."""
    transform = model.transform
    saved = transform.min_size, transform.max_size
    transform.min_size, transform.max_size = (config.min_size,), config.max_size
    try:
        yield
    finally:
        transform.min_size, transform.max_size = saved


# Settings that only say when to stop, log, save or evaluate, or how many threads run.
_PACING_SETTINGS = frozenset(
    {"steps", "threads", "log_every", "checkpoint_every", "eval_every", "eval_at_end"}
)


def changed_settings(saved: dict[str, object], now: dict[str, object]) -> list[str]:
    """One line, ``name: saved -> now``, for each setting of a resumed run that differs from the
    saved run's (``TrainConfig`` as dicts), pacing settings aside (they may change freely)."""
    return [
        f"{name}: {saved[name]!r} -> {now[name]!r}"
        for name in sorted(set(saved) & set(now) - _PACING_SETTINGS)
        if _plain(saved[name]) != _plain(now[name])
    ]


def _plain(value: object) -> object:
    """Tuples as lists, as a saved config holds them."""
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


def _append_log(path: Path, record: dict[str, object]) -> None:
    with path.open("a") as handle:
        handle.write(json.dumps(record) + "\n")


def train(
    config: TrainConfig, out: Path, *, resume: bool, say: Callable[[str], None] = print
) -> dict:
    """Train (or resume) into ``out``; returns the last held-out score (empty when none ran)."""
    torch.manual_seed(config.seed)
    out.mkdir(parents=True, exist_ok=True)
    if any(size < MIN_RESIZE_PX for size in config.train_sizes):
        raise ValueError(f"train_sizes must be >= {MIN_RESIZE_PX} pixels, got {config.train_sizes}")
    model = build_maskrcnn(
        config.arch, len(CLASS_NAMES), min_size=config.min_size, max_size=config.max_size
    )
    model.transform.min_size, model.transform.max_size = training_resize(config)
    params = [p for p in model.parameters() if p.requires_grad]
    optimizer = torch.optim.AdamW(params, lr=config.lr, weight_decay=config.weight_decay)
    step, best, history = 0, -1.0, []
    state_path = out / "state.pt"
    if not resume and state_path.exists():
        raise ValueError(
            f"{out} holds a run ({state_path.name}): pass --resume to go on with it, or give "
            "another --out (starting over here would overwrite its checkpoints and log)"
        )
    if resume and state_path.exists():
        state = load_training_state(state_path)
        load_state(model, state["model"], str(state_path))
        optimizer.load_state_dict(state["optimizer"])
        torch.set_rng_state(state["torch_rng"])
        step, best, history = state["step"], state["best"], state["history"]
        say(f"resumed from {state_path} at step {step}")
        changed = changed_settings(state.get("config", {}), asdict(config))
        if changed:  # a warm restart or a new schedule: allowed, and said
            say("settings changed since the saved run: " + "; ".join(changed))
    elif resume:
        say(f"no {state_path} yet: starting from step 0")
    export = dict(
        arch=config.arch,
        class_names=CLASS_NAMES,
        min_size=config.min_size,
        max_size=config.max_size,
    )

    def save() -> None:
        atomic_save(
            {
                "format": TRAIN_FORMAT,
                "step": step,
                "model": model.state_dict(),
                "optimizer": optimizer.state_dict(),
                "torch_rng": torch.get_rng_state(),
                "best": best,
                "history": history,
                "config": asdict(config),
                **export,
            },
            state_path,
        )
        export_segmenter_checkpoint(model, out / "model.pt", **export)

    cache = SceneCache()
    model.train()
    losses: list[float] = []
    started = time.monotonic()
    score: dict = {}
    while step < config.steps:
        lr = learning_rate(step, config)
        for group in optimizer.param_groups:
            group["lr"] = lr
        images, targets = training_batch(config.seed, step, config.data, cache)
        parts = model(images, targets)
        loss = sum(parts.values())
        if not torch.isfinite(loss):
            values = {k: float(v) for k, v in parts.items()}
            say(f"step {step}: non-finite loss {values}, skipped")
        else:
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, config.clip)
            optimizer.step()
            losses.append(float(loss.detach()))
        step += 1
        if step % config.log_every == 0:
            record = {
                "step": step,
                "lr": lr,
                "loss": float(np.mean(losses)) if losses else math.nan,
                **{k: round(float(v.detach()), 4) for k, v in parts.items()},
                "s_per_step": (time.monotonic() - started) / config.log_every,
            }
            _append_log(out / "log.jsonl", record)
            say(
                " ".join(
                    f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                    for k, v in record.items()
                )
            )
            losses, started = [], time.monotonic()
        if step % config.eval_every == 0 or (config.eval_at_end and step == config.steps):
            with serving_resize(model, config):
                score = held_out_score(model)
            history.append({"step": step, **score})
            _append_log(out / "log.jsonl", {"step": step, "held_out": score})
            say(f"step {step} held-out {score}")
            if score["mean_iou"] > best:
                best = float(score["mean_iou"])
                export_segmenter_checkpoint(model, out / "best.pt", **export)
        if step % config.checkpoint_every == 0 or step == config.steps:
            save()
    return score
