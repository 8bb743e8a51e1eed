"""The field simulation: devices sharing edge servers on one virtual clock."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from edgeis.datasets import open_source
from edgeis.evaluation.field.command import device_specs, lte_trace_profiles, run_field
from edgeis.evaluation.field.costs import EdgeCostModel, from_bench, resolve_cost_model
from edgeis.evaluation.field.edge import ShortfallScheduler, build_scheduler
from edgeis.evaluation.field.engine import DeviceTiming, EdgeSpec, FieldConfig, FieldWorld
from edgeis.evaluation.field.headroom import SHOWN_AGE_PER_WAIT, AgeSensitivity, order_gain_bound
from edgeis.evaluation.field.report import jain_index, knee
from edgeis.evaluation.field.signals import DEVICE_SIGNALS, analyse
from edgeis.evaluation.systems import SYSTEMS
from edgeis.netem import resolve_profile
from edgeis.netem.mix import parse_mix

FIXED = DeviceTiming(measured=False, process_ms=15.0, prepare_ms=9.0, accept_ms=5.0)
SOURCE = "synthetic:easy:frames=30"
MAHIMAHI = Path(__file__).resolve().parents[2] / "shared" / "data" / "traces" / "mahimahi"


def _config(count: int, **kw) -> FieldConfig:
    args = {
        "system": SYSTEMS["bound"],
        "devices": device_specs(count, parse_mix("wifi-5ghz:1,lte:1"), SOURCE, None, 1.0),
        "edge": EdgeCostModel(name="t", frame_ms=120.0, ciia_factor=1.0),
        "seconds": 1.0, "timing": FIXED,
    } | kw  # fmt: skip
    return FieldConfig(**args)


def test_a_run_with_fixed_costs_is_deterministic():
    first, second = run_field(_config(2)), run_field(_config(2))
    assert json.dumps(first) == json.dumps(second)
    summary, (server,) = first
    assert [d["network"] for d in summary["devices"]] == ["wifi-5ghz", "lte"]
    assert all(d["results_per_s"] > 0 for d in summary["devices"])
    received = sum(round(d["results_per_s"] * 1.0) for d in summary["devices"])
    # every result a device got was answered OK; a reply still on its way at the end was not got
    # (one request in flight a device at most)
    assert received <= server["statuses"]["OK"] <= received + len(summary["devices"])
    assert 0.0 < server["utilisation"] <= 1.0


def test_sharing_the_edge_ages_the_masks():
    alone = run_field(_config(1))[0]
    shared = run_field(_config(4))[0]
    assert shared["devices"][0]["mask_age_ms_p50"] > alone["devices"][0]["mask_age_ms_p50"]
    assert shared["devices"][0]["results_per_s"] < alone["devices"][0]["results_per_s"]


def test_two_servers_split_the_devices_by_the_discovery_rule():
    summary, servers = run_field(_config(4, servers=2))
    assert {d["server"] for d in summary["devices"]} == {"edge-0", "edge-1"}
    assert all(s["statuses"].get("OK", 0) > 0 for s in servers)


def test_a_full_queue_is_refused_and_the_device_counts_it():
    config = _config(6, server=EdgeSpec(max_batch=1, max_wait_ms=0.0, queue_capacity=1))
    summary, (server,) = run_field(config)
    assert server["statuses"]["RESOURCE_EXHAUSTED"] == server["refusals"] > 0
    errors = [d["errors"].get("RESOURCE_EXHAUSTED", 0) for d in summary["devices"]]
    # each device may have one refusal still on its way back when the run ends
    assert server["refusals"] - len(errors) <= sum(errors) <= server["refusals"]


def test_batches_form_when_devices_wait_together():
    config = _config(4, server=EdgeSpec(max_batch=4, max_wait_ms=50.0))
    world = FieldWorld(config)
    world.run()
    (edge,) = world.edges.values()
    assert max(edge.counters.batch_sizes) > 1


def test_the_cost_model_scales_batches_by_the_measured_speedup(tmp_path):
    model = EdgeCostModel(name="t", frame_ms=100.0, ciia_factor=0.5, speedup={1: 1.0, 4: 2.0})
    assert model.batch_ms(1, accelerated=False) == 100.0
    assert model.batch_ms(1, accelerated=True) == 50.0
    assert model.batch_ms(3, accelerated=False) == 300.0  # sizes below 4 take batch 1's speed
    assert model.batch_ms(8, accelerated=False) == 400.0
    bench = tmp_path / "edge.json"
    bench.write_text(json.dumps({
        "variants": [{"name": "vanilla", "total_ms": 80.0}, {"name": "+pruning", "total_ms": 60.0}],
        "batching": [{"batch": 1, "frames_per_s": 10.0}, {"batch": 2, "frames_per_s": 9.0}],
    }))  # fmt: skip
    measured = from_bench(bench)
    assert measured.ciia_factor == 0.75 and measured.speedup == {1: 1.0, 2: 0.9}
    assert resolve_cost_model(f"bench:{bench}").frame_ms == 80.0
    assert resolve_cost_model("agx-xavier").speedup == {1: 1.0}
    assert resolve_cost_model("agx-xavier").best_batch(4) == 1  # no gain: batches only wait
    assert model.best_batch(8) == 4 and measured.best_batch(4) == 1
    bench.write_text("{}")
    with pytest.raises(ValueError, match="not a bench edge JSON"):
        from_bench(bench)


def test_fairness_and_knee():
    assert jain_index([2.0, 2.0, 2.0]) == pytest.approx(1.0)
    assert jain_index([1.0, 0.0, 0.0, 0.0]) == pytest.approx(0.25)
    assert knee({1: 0.8, 2: 0.75, 4: 0.7, 8: 0.6}, 0.8) == 4  # 0.70 < 0.72
    assert knee({1: 0.8, 2: 0.79}, 0.8) is None


def test_the_order_bound_hands_every_wait_to_the_least_age_sensitive_device():
    rows = [
        {"iou_per_age_s": 0.3, "queue_wait_ms_mean": 200.0},
        {"iou_per_age_s": 0.1, "queue_wait_ms_mean": 100.0},
        {"iou_per_age_s": None, "queue_wait_ms_mean": 100.0},  # no slope: left out
    ]
    # (0.3 - 0.1) x 1.5 x 0.2 s for the first device, nothing for the least sensitive one
    assert order_gain_bound(rows) == pytest.approx(0.2 * SHOWN_AGE_PER_WAIT * 0.2 / 2)
    same = [{"iou_per_age_s": 0.2, "queue_wait_ms_mean": w} for w in (100.0, 300.0)]
    assert order_gain_bound(same) == 0.0  # equally sensitive: moving waits gains nothing
    assert math.isnan(order_gain_bound([]))


def test_age_sensitivity_is_the_fall_of_iou_per_second_of_mask_age():
    scoring = SimpleNamespace(last=None)
    sensitivity = AgeSensitivity(scoring)
    for age_ms, ious in [(100.0, {1: 0.9, 2: 0.9}), (None, {1: 0.1}), (600.0, {1: 0.7})]:
        scoring.last = SimpleNamespace(ious=ious)
        sensitivity.frame_shown(SimpleNamespace(mask_age_ms=age_ms))
    assert sensitivity.ages_s == [0.1, 0.1, 0.6]  # a frame without a mask shown is left out
    assert sensitivity.iou_per_age_s() == pytest.approx(0.4)  # 0.2 lost over 0.5 s
    assert math.isnan(AgeSensitivity(scoring).iou_per_age_s())


def test_shared_devices_wait_in_the_queue_and_a_lone_one_does_not():
    alone = run_field(_config(1))[0]
    shared = run_field(_config(4, server=EdgeSpec(max_batch=1)))  # one at a time: they queue
    (device,) = alone["devices"]
    window = EdgeSpec().max_wait_ms  # the model is free whenever it sends: the batch's window
    assert device["queue_wait_ms_mean"] == pytest.approx(window)
    assert all(d["queue_wait_ms_mean"] > window for d in shared[0]["devices"])
    assert shared[0]["order_gain_bound"] >= 0.0


def test_devices_get_the_mix_scaled_and_their_own_scenes():
    mix = parse_mix("wifi-5ghz:5,lte:3")
    specs = device_specs(8, mix, "synthetic:medium", None, 30.0)
    assert [s.network for s in specs].count("lte") == 3
    lte = [s.network for s in device_specs(16, mix, "synthetic:medium", None, 30.0)]
    assert lte.count("lte") == 6
    assert [s.source for s in specs][:2] == ["synthetic:medium:seed=0", "synthetic:medium:seed=1"]
    assert len({s.seed for s in specs}) == 8


def test_another_first_seed_is_the_same_field_with_other_scenes_and_links():
    mix = parse_mix("wifi-5ghz:5,lte:3")
    base = device_specs(8, mix, "synthetic:medium", None, 30.0)
    other = device_specs(8, mix, "synthetic:medium", None, 30.0, first_seed=8)
    assert [s.network for s in other] == [s.network for s in base]
    assert [s.profile for s in other] == [s.profile for s in base]
    assert other[0].source == "synthetic:medium:seed=8"
    assert [s.seed for s in other] == [s.seed + 8 for s in base]


def test_each_device_watches_its_scene_for_the_whole_run():
    mix = parse_mix("wifi-5ghz:1")
    (spec,) = device_specs(1, mix, "synthetic:medium", None, 60.0)  # the scene's default: 30 s
    assert len(open_source(spec.source)) == 1800
    (spec,) = device_specs(1, mix, "synthetic:medium:frames=2000", None, 60.0)
    assert len(open_source(spec.source)) == 2000
    with pytest.raises(ValueError, match="900 frames last 30 s, shorter than the run's 60 s"):
        device_specs(1, mix, "synthetic:medium:frames=900", None, 60.0)


@pytest.mark.skipif(not MAHIMAHI.is_dir(), reason="the shared LTE traces are not here")
def test_lte_devices_play_recorded_traces_each_from_its_own_offset():
    profiles = lte_trace_profiles(MAHIMAHI, 4)
    starts = {p.uplink.trace.times_ms[:5] for p in profiles}
    assert len(starts) == 4  # no two links see the same moments
    lte = resolve_profile("lte")
    assert all(p.uplink.delay_ms == lte.uplink.delay_ms and p.uplink.rate_bps is None
               for p in profiles)  # fmt: skip


def test_the_command_writes_the_documented_json(tmp_path):
    out = tmp_path / "field.json"
    done = subprocess.run(
        [sys.executable, "-m", "edgeis.cli", "field", "--devices", "2",
         "--mix", "wifi-5ghz:1,lte:1", "--systems", "bound",
         "--dataset", "synthetic:easy:frames=15", "--seconds", "0.5",
         "--device-ms", "15,9,5", "--ramp", "1,2", "--tile-qualities", "90,80,30", "--alone",
         "--json", str(out)],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    document = json.loads(out.read_text())
    assert document["config"]["tile_qualities"] == "90/80/30"  # as edgeis eval records them
    (system,) = document["systems"]
    assert {"name", "devices", "mean_iou", "fairness_results", "fairness_iou"} <= set(system)
    assert {"name", "network", "fps", "results_per_s", "mean_iou", "false_rate_075",
            "mask_age_ms_p50", "queue_wait_ms_mean", "iou_per_age_s",
            "alone_mean_iou"} <= set(system["devices"][0])  # fmt: skip
    assert set(document["single_device"]) == {"bound"} and document["servers"]
    # the first device alone is the one-device run: the same scene, link and edge
    assert system["devices"][0]["alone_mean_iou"] == document["single_device"]["bound"]
    assert system["devices"][1]["alone_mean_iou"] is not None
    assert sorted(r["devices"] for r in document["ramp"]) == [1, 2] and "bound" in document["knee"]


def test_the_command_refuses_bad_flags_in_one_line(tmp_path):
    done = subprocess.run(
        [sys.executable, "-m", "edgeis.cli", "field", "--mix", "wifi:x", "--json",
         str(tmp_path / "f.json")], capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 2 and done.stderr.count("\n") == 1
    assert done.stderr.startswith("edgeis field: ") and "wifi" in done.stderr
    short = subprocess.run(
        [sys.executable, "-m", "edgeis.cli", "field", "--dataset", "synthetic:easy:frames=30",
         "--seconds", "2", "--json", str(tmp_path / "f.json")],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert short.returncode == 2 and short.stderr.count("\n") == 1
    assert "shorter than the run's 2 s" in short.stderr


def test_the_field_oracle_answers_what_the_servers_oracle_answers():
    from edgeis.datasets import open_source
    from edgeis.evaluation.field.edge import TruthOracle
    from edgeis.server.segmenters import SegmentationTask, SegmenterError
    from edgeis.server.segmenters.oracle import OracleSegmenter

    source = open_source("synthetic:medium:seed=3:frames=20")
    frame = source.frame(12)
    names = ("background", "box", "cylinder", "pipe", "tank")
    sides = (320, 428)  # a 640 x 480 frame reaches the model as 426 x 320
    small = cv2.resize(frame.image, (426, 320), interpolation=cv2.INTER_AREA)
    # as captured; sent at the model's input size, answered there or at the captured size
    for image, result in ((frame.image, None), (small, None), (small, (480, 640))):
        task = SegmentationTask(image=image, frame_id=12, source_ref=source.ref,
                                result_size=result)  # fmt: skip
        (served,) = OracleSegmenter(class_names=names, input_sides=sides).segment([task])
        oracle = TruthOracle(names, sides)
        oracle.expect(source.ref, 12, frame.truth)
        (field,) = oracle.segment([task])
        assert len(field) == len(served) > 0
        for a, b in zip(field, served, strict=True):
            assert a.class_id == b.class_id and np.array_equal(a.mask, b.mask)
            assert a.mask.shape == task.mask_shape
        if task.mask_shape == (480, 640):  # the truth itself
            assert all(np.array_equal(d.mask, frame.truth.mask(k)) for d, k in
                       zip(field, sorted(frame.truth.classes), strict=False))  # fmt: skip
        with pytest.raises(SegmenterError, match="not open"):
            oracle.segment([task])  # each expected request is answered once
    odd = SegmentationTask(image=small[:300], frame_id=12, source_ref=source.ref)
    with pytest.raises(SegmenterError, match="426x300, the source's frame is 640x480 or 426x320"):
        OracleSegmenter(class_names=names, input_sides=sides).segment([odd])


def test_kept_frames_are_the_sources_frames_and_the_bound_sees_no_difference():
    from edgeis.client.interfaces import TrackedMask
    from edgeis.datasets import open_source
    from edgeis.datasets.recent import RecentFrames
    from edgeis.evaluation.transfer_bound import SeenBound, TruthLabelled

    source = open_source("synthetic:easy:seed=1:frames=12")
    kept = RecentFrames(open_source("synthetic:easy:seed=1:frames=12"), keep=2)
    for index in (3, 3, 4, 3, 5, 3):
        a, b = source.frame(index), kept.frame(index)
        assert np.array_equal(a.image, b.image)
        assert np.array_equal(a.truth.instance_map, b.truth.instance_map)
    first = kept.frame(5)
    first.image[:] = 0  # a caller drawing on its frame does not reach the kept one
    assert kept.frame(5).image.any()
    plain, cached = TruthLabelled(SeenBound(source)), TruthLabelled(SeenBound(kept))
    truth = source.frame(2).truth
    masks = [m for m in (truth.mask(i) for i in sorted(truth.classes)) if m.any()]
    shown = [TrackedMask(instance_id=n, class_id=1, score=1.0, mask=m, source_frame=2,
                         method="edge") for n, m in enumerate(masks)]  # fmt: skip
    for tracker in (plain, cached):
        tracker.update(2, source.frame(2).image, shown)
    for index in (4, 8):
        a, b = plain.predict(index, None), cached.predict(index, None)
        assert [m.instance_id for m in a] == [m.instance_id for m in b]
        assert all(np.array_equal(x.mask, y.mask) for x, y in zip(a, b, strict=True))


def test_oracle_order_serves_the_device_showing_the_worst_masks_first() -> None:
    class Shown:
        def __init__(self, iou: float) -> None:
            self.iou = iou

        def shown_iou(self) -> float:
            return self.iou

    scheduler = ShortfallScheduler(max_batch=1, max_wait_ms=0.0, queue_capacity=8)
    for name, iou in (("fresh", 0.9), ("stale", 0.3), ("middling", 0.6), ("stale-too", 0.3)):
        scheduler.offer((Shown(iou), name, None), client=name, now=0.0, timeout_s=1.0)
    served = []
    while len(scheduler):
        scheduler.open(0.0)
        (ticket,), _ = scheduler.take(0.0)
        served.append(ticket.client)
    assert served == ["stale", "stale-too", "middling", "fresh"]  # ties in arrival order


def test_device_signal_order_serves_the_device_its_own_signals_rate_worst_first() -> None:
    class Known:
        def __init__(self, share: float, age_s: float) -> None:
            self.share, self.age_s = share, age_s

        def own_need(self, age_weight_per_s: float) -> float:
            return self.share + age_weight_per_s * self.age_s

    def served(order: str) -> list[str]:
        scheduler = build_scheduler(EdgeSpec(max_batch=1, max_wait_ms=0.0, order=order))
        for name, share, age_s in (("calm", 0.1, 0.2), ("new", 0.5, 0.2), ("old", 0.1, 1.2)):
            scheduler.offer((Known(share, age_s), name, None), client=name, now=0.0, timeout_s=1)
        out = []
        while len(scheduler):
            scheduler.open(0.0)
            (ticket,), _ = scheduler.take(0.0)
            out.append(ticket.client)
        return out

    assert served("new-content") == ["new", "calm", "old"]  # ties in arrival order
    assert served("new-content-age") == ["old", "new", "calm"]  # 0.7 > 0.6 > 0.2
    assert served("arrival") == ["calm", "new", "old"]


def test_signal_analysis_finds_the_signal_that_predicts_iou() -> None:
    rng = np.random.default_rng(0)
    rows = []
    for _ in range(200):
        new = float(rng.random())
        row = {name: float(rng.random()) for name in DEVICE_SIGNALS}
        row.update(new_content_share=new, unmasked=float(rng.integers(0, 3)))
        row["iou"] = 0.9 - 0.5 * new + 0.01 * float(rng.normal())
        rows.append(row)
    result = analyse(rows)
    assert result["correlation"]["new_content_share"] < -0.95
    assert abs(result["correlation"]["confidence"]) < 0.3
    assert result["device_fit_r2"] > 0.95


def test_frames_sent_at_the_models_input_size_cost_fewer_bytes_up():
    import dataclasses

    captured = run_field(_config(1))[0]["devices"][0]
    model_size = dataclasses.replace(SYSTEMS["bound"], send_size="model")
    scaled = run_field(_config(1, system=model_size))[0]["devices"][0]
    assert scaled["offloads"] >= captured["offloads"] > 0
    per_frame = scaled["bytes_up"] / scaled["offloads"]
    assert per_frame < 0.7 * captured["bytes_up"] / captured["offloads"]  # 0.44 x the pixels
    assert scaled["mean_iou"] > 0.5  # the truth, answered at the captured size


def test_a_device_takes_its_hellos_round_trip_as_the_links_latency():
    """The first request to a server greets it; the pipeline's uplink meter keeps that round
    trip (about the link's two one-way delays) and takes it out of each reply's."""
    world = FieldWorld(_config(2))
    world.run()
    wifi, lte = world.devices
    for device in (wifi, lte):
        up, down = device.spec.profile.uplink, device.spec.profile.downlink
        floor_ms = up.delay_ms - up.jitter_ms + down.delay_ms - down.jitter_ms
        assert floor_ms <= device.pipeline.uplink.latency_ms < floor_ms + 60.0
    assert lte.pipeline.uplink.latency_ms > wifi.pipeline.uplink.latency_ms


def test_replies_carry_the_virtual_clocks_times_so_the_devices_meters_repeat():
    """The decoding and encoding the simulated server really does take no virtual time: its
    replies say 0 ms for them, so what a device reads from them (its uplink meter) is the same
    in every run."""
    meters = []
    for _ in range(2):
        world = FieldWorld(_config(2))
        world.run()
        meters.append([device.pipeline.uplink for device in world.devices])
    assert meters[0] == meters[1]
    assert all(meter.rate_bytes_per_ms is not None for meter in meters[0])
