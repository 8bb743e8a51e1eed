"""``edgeis train``: flags -> TrainConfig -> the training loop."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import cv2
import torch

from edgeis.training.evaluate import parse_sizes
from edgeis.training.loop import TrainConfig, train


def add_train_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``edgeis train``."""
    defaults = TrainConfig()
    parser.add_argument(
        "--out", type=Path, required=True, help="folder for state.pt, model.pt, best.pt, log.jsonl"
    )
    parser.add_argument(
        "--seed", type=int, default=defaults.seed, help="seed of the split, order and augmentation"
    )
    parser.add_argument(
        "--resume", action="store_true", help="continue from OUT/state.pt when it exists"
    )
    parser.add_argument("--steps", type=int, default=defaults.steps, help="stop after this step")
    parser.add_argument(
        "--schedule-steps", type=int, default=defaults.schedule_steps, help="cosine decay length"
    )
    parser.add_argument("--threads", type=int, default=defaults.threads, help="torch CPU threads")
    parser.add_argument(
        "--train-sizes",
        type=parse_sizes,
        default=defaults.train_sizes,
        help="short sides drawn per training image, e.g. 224,256,288,320 (default: 256 only)",
    )
    parser.add_argument("--lr", type=float, default=defaults.lr, help="peak AdamW learning rate")
    parser.add_argument(
        "--eval-every", type=int, default=defaults.eval_every, help="steps between validations"
    )
    parser.add_argument(
        "--checkpoint-every", type=int, default=defaults.checkpoint_every,
        help="steps between saved training states",
    )  # fmt: skip


def train_command(args: argparse.Namespace) -> int:
    """Run ``edgeis train``; 0 on success."""
    config = dataclasses.replace(
        TrainConfig(),
        seed=args.seed,
        steps=args.steps,
        schedule_steps=args.schedule_steps,
        train_sizes=tuple(args.train_sizes),
        threads=args.threads,
        lr=args.lr,
        eval_every=args.eval_every,
        checkpoint_every=args.checkpoint_every,
    )
    torch.set_num_threads(config.threads)
    cv2.setNumThreads(1)
    train(config, args.out, resume=args.resume, say=lambda line: print(line, flush=True))
    return 0
