"""The batch limit and precision the server picks for its hardware."""

from __future__ import annotations

import json

import pytest

from edgeis.server.config import SegmenterConfig, ServerConfig
from edgeis.server.hardware import (
    CACHED,
    CONFIGURED,
    MEASURED,
    BatchChoice,
    BatchTimes,
    batch_candidates,
    choose_batch,
    measure_batches,
    native_bfloat16,
    pick_batch,
    read_cached,
    store_cached,
)


def test_candidates_are_powers_of_two_up_to_the_limit_and_the_limit():
    assert batch_candidates(1) == (1,)
    assert batch_candidates(4) == (1, 2, 4)
    assert batch_candidates(6) == (1, 2, 4, 6)
    with pytest.raises(ValueError, match="max_batch"):
        batch_candidates(0)


def test_each_size_is_timed_against_single_calls_in_the_same_round():
    # The machine is twice as fast in the second round; batch 2 is 1.2 x batch 1 in both.
    times = BatchTimes({1: (10.0, 20.0), 2: (12.0, 24.0)})
    assert times.frames_per_s() == {1: 15.0, 2: 18.0}
    assert times.against_single() == pytest.approx({1: 1.0, 2: 1.2})
    with pytest.raises(ValueError, match="same number"):
        BatchTimes({1: (10.0, 20.0), 2: (12.0,)})
    with pytest.raises(ValueError, match="> 0"):
        BatchTimes({1: (0.0,)})


def test_the_smallest_batch_within_the_margin_of_the_best_wins():
    def rounds(*ratios):  # each size's frames a second against batch 1, in two rounds
        return BatchTimes({2**i: (10.0 * r, 20.0 * r) for i, r in enumerate(ratios)})

    assert choose_batch(rounds(1.0, 1.2, 1.1)) == 2
    assert choose_batch(rounds(1.0, 0.9, 0.8)) == 1
    assert choose_batch(rounds(1.0, 1.0)) == 1  # a tie goes to the smaller
    # A larger batch has to beat the margin: 3% more is within the noise, 10% more is not.
    assert choose_batch(rounds(1.0, 1.12, 1.15)) == 2
    assert choose_batch(rounds(1.0, 1.12, 1.25)) == 4
    assert choose_batch(rounds(1.0, 1.12, 1.15), margin=0.0) == 4
    # A drifting machine: batch 1's median round is fastest, but batch 2 wins every round.
    drift = BatchTimes({1: (30.0, 10.0, 11.0), 2: (33.0, 12.0, 13.0)})
    assert drift.frames_per_s()[1] > 0 and choose_batch(drift) == 2


class FakeModel:
    """A model call costs 10 ms plus ``per_frame`` ms a frame, on a fake clock."""

    def __init__(self, per_frame_ms: float) -> None:
        self.now = 0.0
        self.per_frame_ms = per_frame_ms
        self.calls: list[int] = []

    def clock(self) -> float:
        return self.now

    def run(self, indices) -> None:
        self.calls.append(len(indices))
        self.now += (10.0 + self.per_frame_ms * len(indices)) / 1e3


def test_measured_throughput_serves_every_frame_at_every_size():
    model = FakeModel(per_frame_ms=30.0)
    times = measure_batches(model.run, 4, (1, 2, 4), rounds=2, clock=model.clock)
    assert times.rounds[1] == pytest.approx((4 / (4 * 0.040),) * 2)
    assert times.rounds[4] == pytest.approx((4 / 0.130,) * 2)
    assert model.calls == [1, 2, 4] + [1, 1, 1, 1, 2, 2, 4] * 2  # warm-up, then two rounds
    with pytest.raises(ValueError, match="cannot fill"):
        measure_batches(model.run, 2, (1, 4), clock=model.clock)
    with pytest.raises(ValueError, match="rounds"):
        measure_batches(model.run, 4, (1, 4), rounds=0, clock=model.clock)


def test_the_cache_keeps_figures_by_key_and_refuses_a_foreign_file(tmp_path):
    path = tmp_path / "cal" / "batch.json"
    a, b = BatchTimes({1: (4.0, 4.2), 2: (3.5, 3.6)}), BatchTimes({1: (9.0,)})
    assert read_cached(path, "a") is None
    store_cached(path, "a", a)
    store_cached(path, "b", b)
    assert read_cached(path, "a") == a and read_cached(path, "b") == b
    assert read_cached(path, "c") is None
    foreign = tmp_path / "other.json"
    foreign.write_text(json.dumps({"format": "something else"}))
    with pytest.raises(ValueError, match="not a batch calibration file"):
        read_cached(foreign, "a")
    with pytest.raises(ValueError, match="not a batch calibration file"):
        store_cached(foreign, "a", b)


def test_a_cache_of_the_older_format_is_measured_again_and_replaced(tmp_path):
    path = tmp_path / "batch.json"
    old = {"format": "edgeis-batch-calibration/1", "entries": {"a": {"1": 5.4, "4": 8.9}}}
    path.write_text(json.dumps(old))
    assert read_cached(path, "a") is None
    store_cached(path, "a", BatchTimes({1: (4.0,)}))
    document = json.loads(path.read_text())
    assert document["format"] == "edgeis-batch-calibration/2"
    assert document["entries"] == {"a": {"rounds": {"1": [4.0]}}}


class Named:
    def __init__(self, name: str) -> None:
        self.name, self.class_names, self.arch = name, ("background", "box"), "compact-fpn"
        self.input_sides = (0, 0)
        self.batches: list[int] = []

    def segment(self, tasks):
        self.batches.append(len(tasks))
        return [[] for _ in tasks]


def test_calibration_off_or_an_oracle_keeps_the_configured_limit(tmp_path):
    off = ServerConfig(max_batch=4, calibrate_batch=False, calibration_file=tmp_path / "c.json")
    model = Named("maskrcnn")
    assert pick_batch(model, off).source == CONFIGURED and pick_batch(model, off).batch == 4
    assert model.batches == [] and not (tmp_path / "c.json").exists()
    on = ServerConfig(max_batch=2, calibration_file=tmp_path / "c.json")
    assert pick_batch(Named("oracle"), on) == BatchChoice(2, CONFIGURED)


def test_a_model_is_timed_once_then_its_figures_are_read_back(tmp_path):
    weights = tmp_path / "w.pt"
    weights.write_bytes(b"weights")
    config = ServerConfig(
        max_batch=2,
        calibration_file=tmp_path / "c.json",
        segmenter=SegmenterConfig(weights=weights),
    )
    model = Named("maskrcnn")
    first = pick_batch(model, config)
    assert first.source == MEASURED and set(first.frames_per_s) == {1, 2}
    assert first.batch == choose_batch(first.times)
    assert "batch limit" in first.describe() and "frames/s by batch size 1:" in first.describe()
    assert "median of 6 rounds" in first.describe()
    timed = len(model.batches)
    again = pick_batch(model, config)
    assert again.source == CACHED and again.times == first.times
    assert len(model.batches) == timed  # not timed again
    weights.write_bytes(b"other weights")  # another model: measured anew
    assert pick_batch(model, config).source == MEASURED


def test_native_bfloat16_is_a_property_of_the_device():
    assert native_bfloat16("cpu") in (True, False)
    assert native_bfloat16("meta") is False


def test_the_server_reports_its_batch_choice_in_hello_replies_and_stats():
    from edgeis.protocol import Hello
    from edgeis.server.service import SegmentationServer

    config = ServerConfig(max_batch=2, calibrate_batch=False)
    server = SegmentationServer(config, Named("maskrcnn"), batch_source=MEASURED)
    hello = Hello(client_id="c", fx=1.0, fy=1.0, cx=0.0, cy=0.0, width=8, height=8, fps=30.0)
    reply = server._hello(hello)
    assert (reply.max_batch, reply.batch_source, reply.accelerated) == (
        2,
        MEASURED,
        config.segmenter.accelerate,
    )
    stats = server.stats()
    assert (stats.max_batch, stats.batch_source) == (2, MEASURED)


def test_calibration_flags_reach_the_server_config(tmp_path):
    from edgeis.server.daemon import build_parser, config_from_args

    parser = build_parser()
    path = tmp_path / "c.json"
    given = ["--no-calibrate-batch", "--calibration-file", str(path)]
    config = config_from_args(parser.parse_args(given))
    assert not config.calibrate_batch and config.calibration_file == path
    assert config_from_args(parser.parse_args([])).calibrate_batch


def test_the_calibration_bench_cuts_rounds_into_windows_and_decides_each():
    from edgeis.bench.calibration import most_frames_per_s, windows

    times = BatchTimes({1: (10.0, 20.0, 30.0, 40.0, 50.0), 2: (11.0, 19.0, 33.0, 44.0, 60.0)})
    cut = windows(times, 2)
    assert [w.rounds[1] for w in cut] == [(10.0, 20.0), (30.0, 40.0)]  # the tail dropped
    assert [most_frames_per_s(w) for w in cut] == [1, 2]  # a tie of 15 goes to the smaller
