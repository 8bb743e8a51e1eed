"""Training: deterministic batches, the lr schedule, atomic checkpoints, resumption."""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from edgeis.server.segmenters.maskrcnn import build_maskrcnn, default_weights_path, read_checkpoint
from edgeis.training.checkpoint import atomic_save, load_training_state
from edgeis.training.checkpoint import main as checkpoint_main
from edgeis.training.command import add_train_arguments
from edgeis.training.data import DataConfig, SceneCache, training_batch
from edgeis.training.loop import (
    TrainConfig,
    learning_rate,
    serving_resize,
    train,
    training_resize,
)
from edgeis.training.split import HELD_OUT_SPECS, TRAIN_SEEDS, is_held_out


def test_batches_are_a_function_of_seed_and_step() -> None:
    config = DataConfig(batch=2, scenes_per_window=2)
    cache = SceneCache()
    images, targets = training_batch(0, 3, config, cache)
    again, again_targets = training_batch(0, 3, config, SceneCache())
    assert all(torch.equal(a, b) for a, b in zip(images, again, strict=True))
    for target, other in zip(targets, again_targets, strict=True):
        n = len(target["labels"])
        assert target["boxes"].shape == (n, 4) and target["masks"].shape == (n, 480, 640)
        assert torch.equal(target["boxes"], other["boxes"])
        assert (target["boxes"][:, 2:] > target["boxes"][:, :2]).all()
    assert images[0].shape == (3, 480, 640) and images[0].dtype == torch.float32


def test_training_and_held_out_seeds_are_disjoint() -> None:
    assert not any(is_held_out(seed) for seed in TRAIN_SEEDS)
    assert all(is_held_out(int(spec.split("seed=")[1])) for spec in HELD_OUT_SPECS)


def test_learning_rate_warms_up_then_decays() -> None:
    config = TrainConfig(lr=1e-3, warmup=10, schedule_steps=100, lr_floor=0.1)
    assert learning_rate(0, config) < learning_rate(9, config) <= 1e-3
    assert abs(learning_rate(10, config) - 1e-3) < 1e-9
    assert abs(learning_rate(100, config) - 1e-4) < 1e-9


def test_atomic_save_leaves_no_temporary(tmp_path: Path) -> None:
    atomic_save({"a": torch.zeros(2)}, tmp_path / "x.pt")
    assert [p.name for p in tmp_path.iterdir()] == ["x.pt"]


def test_train_writes_checkpoints_and_resumes(tmp_path: Path) -> None:
    config = TrainConfig(
        steps=2,
        min_size=96,
        max_size=128,
        log_every=1,
        checkpoint_every=1,
        eval_every=1000,
        eval_at_end=False,
        data=DataConfig(batch=1, scenes_per_window=1),
    )
    lines: list[str] = []
    train(config, tmp_path, resume=False, say=lines.append)
    state = load_training_state(tmp_path / "state.pt")
    assert state["step"] == 2 and (tmp_path / "model.pt").is_file()
    with pytest.raises(ValueError, match="--resume"):  # a second run would overwrite the first
        train(config, tmp_path, resume=False, say=lines.append)
    train(replace(config, steps=3, lr=5e-4), tmp_path, resume=True, say=lines.append)
    assert load_training_state(tmp_path / "state.pt")["step"] == 3
    assert any("resumed" in line for line in lines)
    assert any("settings changed" in line and "lr: 0.001 -> 0.0005" in line for line in lines)
    assert not any("steps:" in line for line in lines)  # pacing settings are not reported
    records = [json.loads(line) for line in (tmp_path / "log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in records if "loss" in r] == [1, 2, 3]


def test_checkpoint_scoring_refuses_training_seeds(tmp_path):
    from edgeis.training.evaluate import main as evaluate_main

    with pytest.raises(SystemExit, match="held-out seeds"):
        evaluate_main(["--weights", str(tmp_path / "w.pt"), "--seeds", "998-1003"])
    with pytest.raises(SystemExit, match=r"score in 0\.\.1"):
        evaluate_main(["--weights", str(tmp_path / "w.pt"), "--score-threshold", "1.5"])


def test_checkpoint_resize_is_rewritten_and_the_rest_kept(tmp_path) -> None:
    """``python -m edgeis.training.checkpoint`` writes the resize validation picked."""
    source = default_weights_path()
    before = read_checkpoint(source, None)
    out = tmp_path / "resized.pt"
    assert checkpoint_main(["--weights", str(source), "--out", str(out), "--min-size", "200"]) == 0
    after = read_checkpoint(out, None)
    assert after.min_size == 200
    assert after.max_size == math.ceil(200 * before.max_size / before.min_size)
    assert (after.arch, after.class_names) == (before.arch, before.class_names)
    assert all(torch.equal(after.state_dict[k], v) for k, v in before.state_dict.items())
    with pytest.raises(SystemExit, match="--min-size 20"):
        checkpoint_main(["--weights", str(source), "--out", str(out), "--min-size", "20"])
    not_ours = tmp_path / "plain.pt"
    torch.save({"w": torch.zeros(2)}, not_ours)
    with pytest.raises(ValueError, match="not an edgeIS checkpoint"):
        checkpoint_main(["--weights", str(not_ours), "--out", str(out), "--min-size", "200"])


def test_multi_scale_training_draws_sizes_and_serves_at_min_size(tmp_path: Path) -> None:
    config = TrainConfig(
        steps=1,
        min_size=96,
        max_size=128,
        train_sizes=(80, 96, 112),
        log_every=1,
        checkpoint_every=1,
        eval_every=1000,
        eval_at_end=False,
        data=DataConfig(batch=1, scenes_per_window=1),
    )
    assert training_resize(config) == ((80, 96, 112), 150)
    assert training_resize(replace(config, train_sizes=())) == ((96,), 128)
    model = build_maskrcnn("compact-fpn", 3, min_size=96, max_size=128)
    model.transform.min_size, model.transform.max_size = training_resize(config)
    with serving_resize(model, config):
        assert (model.transform.min_size, model.transform.max_size) == ((96,), 128)
    assert model.transform.min_size == (80, 96, 112)  # restored
    train(config, tmp_path, resume=False, say=lambda line: None)
    exported = read_checkpoint(tmp_path / "model.pt", None)
    assert (exported.min_size, exported.max_size) == (96, 128)
    with pytest.raises(ValueError, match="train_sizes must be >= 64"):
        train(replace(config, train_sizes=(32,)), tmp_path, resume=False)


def test_train_flags_take_training_sizes() -> None:
    parser = argparse.ArgumentParser()
    add_train_arguments(parser)
    args = parser.parse_args(["--out", "x", "--train-sizes", "256,320"])
    assert args.train_sizes == [256, 320]
    assert parser.parse_args(["--out", "x"]).train_sizes == ()
    with pytest.raises(SystemExit):
        parser.parse_args(["--out", "x", "--train-sizes", "256,32"])


def test_train_config_refuses_intervals_that_would_divide_by_zero() -> None:
    with pytest.raises(ValueError, match="eval_every must be >= 1, got 0"):
        TrainConfig(eval_every=0)
    with pytest.raises(ValueError, match="lr > 0"):
        TrainConfig(lr=0.0)
