"""Sim mode: the live device components on a virtual clock, deterministic under fixed costs."""

from __future__ import annotations

import dataclasses
import json

import pytest

from edgeis.datasets import open_source
from edgeis.encoding.config import EncodingConfig
from edgeis.evaluation.edge_profiles import (
    PUBLISHED,
    EdgeProfile,
    resolve_edge_profile,
    with_ciia,
)
from edgeis.evaluation.field import edge as edge_module
from edgeis.evaluation.flags import tile_qualities
from edgeis.evaluation.runs import EvalConfig, run_one
from edgeis.evaluation.sim import DeviceTiming, EdgeModel, SimConfig, simulate
from edgeis.evaluation.systems import SYSTEMS, resolve_systems
from edgeis.server.config import SegmenterConfig
from edgeis.server.segmenters import SegmentationTask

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
        with_ciia(xavier, "half")
    assert with_ciia(xavier, "0.5").latency_ms(accelerated=True) == pytest.approx(
        0.5 * xavier.model_ms
    )  # a given share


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


class _RecordingModel:
    """A segmenter that keeps the tasks it is given and finds nothing."""

    name = "maskrcnn"
    input_sides = (240, 320)

    def __init__(self) -> None:
        self.tasks: list[SegmentationTask] = []

    def segment(self, tasks):
        self.tasks += tasks
        return [[] for _ in tasks]


def test_an_edge_model_is_given_the_frames_as_the_device_encoded_them(monkeypatch):
    """With an ``EdgeModel`` the edge decodes each request and hands the frame, its priors and
    the size to answer at to the model, which says its input size in the HelloReply: a device
    sending at the model's size sends 320 x 240 frames of its 640 x 480 camera and asks for the
    answer at 640 x 480; an accelerated system gets the accelerated model."""
    fake = _RecordingModel()
    built = []

    def load(config):
        built.append(config.accelerate)
        return fake

    monkeypatch.setattr(edge_module, "_load_model", load)
    system = dataclasses.replace(SYSTEMS["edgeis-best-effort"], send_size="model")
    report = simulate(dataclasses.replace(_config(), system=system, model=EdgeModel()))
    assert built == [True]
    # The last request's reply may land after the run's end.
    assert report.offloads_answered <= len(fake.tasks) <= report.offloads_answered + 1
    assert report.offloads_answered >= 2
    assert {task.image.shape for task in fake.tasks} == {(240, 320, 3)}
    assert {task.result_size for task in fake.tasks} == {(480, 640)}
    assert report.mean_iou == 0.0  # nothing found: nothing shown
    with pytest.raises(ValueError, match="a Mask R-CNN, not 'oracle'"):
        EdgeModel(segmenter=SegmenterConfig(name="oracle"))


def test_the_bundled_model_at_the_edge_scores_below_the_ground_truth_on_the_same_sends():
    """The bundled Mask R-CNN on the encoded frames, in place of the oracle: the same requests
    are answered (best-effort sends on fixed device costs), its masks score above nothing and
    below the truth's."""
    oracle = simulate(_config())
    model = simulate(dataclasses.replace(_config(), model=EdgeModel()))
    assert model.offloads_answered == oracle.offloads_answered >= 2
    assert 0.3 < model.mean_iou < oracle.mean_iou


def test_the_edge_model_runs_in_sim_mode_only(tmp_path):
    with pytest.raises(ValueError, match="runs in sim mode"):
        EvalConfig(
            systems=(SYSTEMS["edgeis"],), mode="live", edge=PUBLISHED["agx-xavier"],
            seconds=1.0, seeds=1, timing=FIXED, dataset="synthetic:easy", network="lte",
            motion="medium", model=EdgeModel(),
        )  # fmt: skip


def test_tile_qualities_reach_the_devices_encoder_and_the_clients_flags():
    """A system's tile qualities are what its simulated device codes its tiles with (lower
    qualities, fewer bytes a request) and what a live run passes to edgeis-client."""
    tiles = SYSTEMS["edgeis-old-default"]
    coarse = dataclasses.replace(tiles, tile_qualities=(10, 10, 5))
    default = simulate(dataclasses.replace(_config(), system=tiles))
    low = simulate(dataclasses.replace(_config(), system=coarse))
    assert low.offloads_sent >= default.offloads_sent >= 2  # smaller frames go sooner
    assert low.bytes_up / low.offloads_sent < 0.8 * default.bytes_up / default.offloads_sent
    assert coarse.encoding().high == 10 and tiles.encoding() == EncodingConfig()
    assert coarse.tile_qualities_text() == "10/10/5" and tiles.tile_qualities_text() is None
    flags = coarse.client_flags()
    assert flags[flags.index("--encoding-medium") + 1] == "10"
    assert "--encoding-high" not in tiles.client_flags()
    assert tile_qualities("90,80,30") == (90, 80, 30)
    for bad, words in (("90,80", "three qualities"), ("90,80,0", "in 1..100")):
        with pytest.raises(ValueError, match=words):
            tile_qualities(bad)


def test_a_run_longer_than_a_scenes_default_length_gets_the_frames_it_needs():
    """A synthetic scene lasts 30 s by default; a longer run lengthens every seed's scene (its
    first frames are the same), rather than ending when the scene does."""
    config = EvalConfig(
        systems=(SYSTEMS["edgeis"],), mode="sim", edge=PUBLISHED["agx-xavier"], seconds=45.0,
        seeds=2, timing=FIXED, dataset="synthetic:easy", network="lte", motion="slow",
    )  # fmt: skip
    assert [len(open_source(s)) for s in config.sources()] == [1350, 1350]
    short = dataclasses.replace(config, seconds=10.0)
    assert short.sources()[1] == "synthetic:easy:seed=1:motion=slow"
