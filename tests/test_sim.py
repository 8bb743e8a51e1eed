"""Sim mode: the live device components on a virtual clock, deterministic under fixed costs."""

from __future__ import annotations

import dataclasses
import json

import pytest

from edgeis.evaluation.edge_profiles import (
    PUBLISHED,
    EdgeProfile,
    resolve_edge_profile,
    with_ciia,
)
from edgeis.evaluation.runs import EvalConfig, run_one
from edgeis.evaluation.sim import DeviceTiming, SimConfig, simulate
from edgeis.evaluation.systems import SYSTEMS, resolve_systems

FIXED = DeviceTiming(measured=False, process_ms=10.0, prepare_ms=5.0, accept_ms=3.0)


def _config(model_ms: float = 60.0, network: str = "lte") -> SimConfig:
    return SimConfig(
        system=SYSTEMS["best-effort"], source="synthetic:easy:seed=0:frames=30",
        network=network, edge=EdgeProfile(name="t", model_ms=model_ms, source="test"),
        seconds=1.0, timing=FIXED,
    )  # fmt: skip


def test_sim_is_deterministic_and_pays_network_plus_model_time():
    first, second = simulate(_config()), simulate(_config())
    assert first == second
    assert first.frames + first.dropped == 30 and first.fps == pytest.approx(30.0)
    assert first.offloads_answered >= 2
    assert first.rtt_ms_p50 > 41.0 + 60.0  # LTE base RTT + model time, plus upload
    assert first.bytes_up > 10_000 and first.bytes_down > 0
    assert 0.0 < first.mean_iou <= 1.0


def test_a_slower_edge_gives_older_masks():
    fast, slow = simulate(_config(model_ms=30.0)), simulate(_config(model_ms=400.0))
    assert slow.mask_age_ms_p50 > fast.mask_age_ms_p50
    assert slow.offloads_answered < fast.offloads_answered


def test_edge_profiles_and_systems_resolve():
    published = [PUBLISHED[n].model_ms for n in ("desktop-gpu", "agx-xavier", "jetson-tx2")]
    assert published == sorted(published) and PUBLISHED["jetson-tx2"].model_ms == 400.0
    xavier = resolve_edge_profile("agx-xavier")
    assert xavier.latency_ms(accelerated=True) == pytest.approx(0.52 * xavier.model_ms)
    assert resolve_edge_profile("ms:25").model_ms == 25.0
    with pytest.raises(ValueError, match="unknown edge profile"):
        resolve_edge_profile("tpu")
    assert [s.name for s in resolve_systems("edgeis,eaar")] == ["edgeis", "eaar"]
    with pytest.raises(ValueError, match="unknown systems"):
        resolve_systems("edgeis,cloud-only")


def _mobile(model_ms: float) -> SimConfig:
    return dataclasses.replace(
        _config(model_ms=10.0), system=SYSTEMS["mobile-only"],
        mobile=EdgeProfile(name="phone", model_ms=model_ms, source="test"),
    )  # fmt: skip


def test_mobile_only_sends_nothing_and_its_model_time_sets_the_mask_age():
    fast, slow = simulate(_mobile(50.0)), simulate(_mobile(300.0))
    assert fast.bytes_up == fast.bytes_down == 0 and fast.offloads_answered >= 5
    assert fast.rtt_ms_p50 == pytest.approx(50.0)  # the "round trip" is the model run
    assert fast.fps == pytest.approx(30.0)  # the model has its own accelerator thread
    assert slow.mask_age_ms_p50 > fast.mask_age_ms_p50 + 200.0
    assert slow.offloads_answered < fast.offloads_answered
    with pytest.raises(ValueError, match="mobile profile"):
        simulate(dataclasses.replace(_mobile(50.0), mobile=None))


def test_ciia_factor_is_the_papers_or_a_measured_bench_ratio(tmp_path):
    xavier = resolve_edge_profile("agx-xavier")
    assert with_ciia(xavier, "paper").latency_ms(accelerated=True) == pytest.approx(
        0.52 * xavier.model_ms
    )
    bench = tmp_path / "edge.json"
    variants = [{"name": "vanilla", "total_ms": 200.0}, {"name": "+pruning", "total_ms": 180.0}]
    bench.write_text(json.dumps({"variants": variants}))
    measured = with_ciia(xavier, f"bench:{bench}")
    assert measured.latency_ms(accelerated=True) == pytest.approx(0.9 * xavier.model_ms)
    assert measured.latency_ms(accelerated=False) == xavier.model_ms
    assert str(bench) in measured.ciia_source
    bench.write_text(json.dumps({"variants": variants[:1]}))
    with pytest.raises(ValueError, match="'vanilla' and '\\+pruning'"):
        with_ciia(xavier, f"bench:{bench}")
    with pytest.raises(ValueError, match="unknown CIIA factor"):
        with_ciia(xavier, "0.5")


def test_the_bound_system_beats_a_tracker_on_the_same_timing_and_is_sim_only(tmp_path):
    """``bound`` shows, on the same sends and edge timing, only what the newest result's frame
    saw of each object: it scores above a motion-vector tracker run the same way, and there is
    no live device to run it on."""
    bound_system = SYSTEMS["bound"]
    same_timing = dataclasses.replace(bound_system, name="mv", tracker="eaar", sim_only=False)
    bound = simulate(dataclasses.replace(_config(), system=bound_system))
    tracked = simulate(dataclasses.replace(_config(), system=same_timing))
    assert bound.offloads_answered == tracked.offloads_answered >= 2
    assert bound.mask_age_ms_p50 == tracked.mask_age_ms_p50
    assert bound.mean_iou > tracked.mean_iou
    # Each object where any result saw it: a superset of the latest result's view, within it.
    every = simulate(dataclasses.replace(_config(), system=SYSTEMS["bound-all"]))
    assert every.offloads_answered == bound.offloads_answered
    assert every.mean_iou >= bound.mean_iou
    live = EvalConfig(
        systems=(bound_system,), mode="live", edge=PUBLISHED["agx-xavier"], seconds=1.0,
        seeds=1, timing=FIXED, dataset="synthetic:easy", network="lte", motion="medium",
    )  # fmt: skip
    with pytest.raises(ValueError, match="sim mode only"):
        run_one(live, bound_system, 0, tmp_path)
