"""Load test pieces: the device mix, server choice, Stats summaries, the stage verdicts."""

from __future__ import annotations

import math
from collections import Counter

import pytest

from edgeis.client.discovery import choose_server
from edgeis.client.report import ClientReport
from edgeis.loadtest.report import StageResult, device_row, network_round_trip_ms
from edgeis.loadtest.watch import StatsLog
from edgeis.netem.mix import assign_networks, parse_mix
from edgeis.protocol import Stats


def test_mix_parses_and_scales_with_interleaving():
    mix = parse_mix("wifi-5ghz:5,lte:3")
    assert [(e.network, e.count) for e in mix] == [("wifi-5ghz", 5), ("lte", 3)]
    eight = assign_networks(mix, 8)
    assert Counter(eight) == {"wifi-5ghz": 5, "lte": 3}
    assert eight[:2] == ["wifi-5ghz", "lte"]  # the first devices span the mix
    assert Counter(assign_networks(mix, 16)) == {"wifi-5ghz": 10, "lte": 6}
    assert sum(Counter(assign_networks(mix, 3)).values()) == 3


def test_mix_refuses_unknown_profiles_and_empty_entries():
    with pytest.raises(ValueError, match="unknown network profile"):
        parse_mix("wifi-6ghz:2")
    with pytest.raises(ValueError, match="empty entry"):
        parse_mix("lte:2,,wifi-5ghz:1")


def test_idle_servers_share_clients_evenly_and_stably():
    loads = {"edge-0": 0.0, "edge-1": 0.0}
    picks = Counter(choose_server(loads, f"session-{n}") for n in range(400))
    assert 160 < picks["edge-0"] < 240  # not all on the smallest id
    assert choose_server(loads, "session-7") == choose_server(dict(loads), "session-7")


def test_loaded_server_sheds_clients_and_empty_directory_gives_none():
    loads = {"edge-0": 0.5, "edge-1": 0.0}
    assert {choose_server(loads, f"s{n}") for n in range(50)} == {"edge-1"}
    near = {"edge-0": 0.1, "edge-1": 0.0}  # within the tolerance: still shared
    assert len({choose_server(near, f"s{n}") for n in range(50)}) == 2
    assert choose_server({}, "s") is None


def _stats(sid: str, t: float, requests: int, batches: int, mean_batch: float, depth: int) -> Stats:
    return Stats(
        server_id=sid, time_s=t, queue_depth=depth, queue_capacity=32, in_flight=0,
        requests_total=requests, errors_total=requests // 10, batches_total=batches,
        mean_batch_size=mean_batch, model_ms_p50=40.0, clients=2,
    )  # fmt: skip


def test_stats_log_summarises_a_stage_as_deltas():
    log = StatsLog()
    log.add(_stats("edge-0", 100.0, 10, 10, 1.0, 0))
    log.add(_stats("edge-0", 101.0, 30, 20, 1.5, 2))
    log.add(_stats("edge-0", 102.0, 50, 30, 5 / 3, 4))
    (summary,) = log.summarise(since_s=100.5)
    assert summary.requests == 40 and summary.batches == 20
    assert summary.mean_batch_size == pytest.approx((50 - 10) / 20)
    assert summary.queue_depth_mean == 3.0 and summary.queue_depth_max == 4
    (silent,) = log.summarise(since_s=200.0)  # nothing published in the stage: said so
    assert silent.samples == 0 and silent.requests == 0 and math.isnan(silent.model_ms_p50)


def _report(fps: float, age_p95: float, answered: int = 10) -> ClientReport:
    return ClientReport(
        client_id="device-0", server_id="edge-0", tracker="hold", seconds=10.0, frames=300,
        dropped=0, fps=fps, offloads_sent=answered, offloads_answered=answered,
        offloads_failed=0, no_server=0, errors={}, rtt_ms_p50=50.0, rtt_ms_p95=80.0,
        device_ms_p50=1.0, device_ms_p95=2.0, mask_age_ms_p50=age_p95 / 2,
        mask_age_ms_p95=age_p95, mean_iou=0.9, false_rate_05=0.0, false_rate_075=0.1,
        objects_scored=100, bytes_up=answered * 50_000, bytes_down=answered * 1000,
    )  # fmt: skip


def test_device_targets_use_the_profile_round_trip_and_model_time():
    rtt = network_round_trip_ms("lte", 50_000)
    assert rtt == pytest.approx(41.0 + 50_000 * 8 / 10e6 * 1e3)
    bound = 3 * (rtt + 60.0)
    good = device_row(_report(30.0, bound - 1), "lte", 60.0)
    assert good.meets_fps and good.meets_age and good.age_bound_ms == pytest.approx(bound)
    late = device_row(_report(30.0, bound + 1), "lte", 60.0)
    slow = device_row(_report(20.0, 10.0), "lte", 60.0)
    assert not late.meets_age and not slow.meets_fps
    stage = StageResult(clients=2, seconds=10.0, devices=(good, late), servers=(), load_average=1.0)
    assert stage.saturated and stage.to_dict()["devices_meeting_targets"] == 1


def test_device_flags_pass_on_to_every_client():
    import argparse

    from edgeis.loadtest.command import add_loadtest_arguments, config_from_args

    parser = argparse.ArgumentParser()
    add_loadtest_arguments(parser)
    args = parser.parse_args(["--mix", "wifi-5ghz:1", "--tracker", "flow", "--preload"])
    assert config_from_args(args).client_flags == ("--tracker", "flow", "--preload")
    plain = parser.parse_args(["--mix", "wifi-5ghz:1"])
    assert config_from_args(plain).client_flags == ()


def test_the_servers_device_reaches_every_mask_rcnn_server():
    import argparse

    from edgeis.loadtest.command import add_loadtest_arguments, config_from_args
    from edgeis.loadtest.site import server_flags

    parser = argparse.ArgumentParser()
    add_loadtest_arguments(parser)
    args = parser.parse_args(["--segmenter", "maskrcnn", "--server-device", "cuda"])
    flags = server_flags(config_from_args(args), "tcp/127.0.0.1:7447")
    assert flags[flags.index("--device") + 1] == "cuda"
    assert flags[flags.index("--connect") + 1] == "tcp/127.0.0.1:7447"
    oracle = config_from_args(parser.parse_args(["--server-device", "cuda"]))
    assert "--device" not in server_flags(oracle, "tcp/127.0.0.1:7447")  # no model to place
    assert config_from_args(parser.parse_args([])).server_device == "cpu"
