"""The acceleration sweep: the share a gain needs, its flags, and one small run end to end."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from edgeis.evaluation.ciia_sweep import main, parse_factors, share_for_gain
from edgeis.evaluation.edge_profiles import resolve_edge_profile, with_ciia


def test_the_share_a_gain_needs_is_interpolated_between_the_points_that_bracket_it():
    points = [(1.0, 0.0), (0.9, 0.01), (0.8, 0.03), (0.5, 0.08)]
    assert share_for_gain(points, 0.02) == pytest.approx(0.85)
    assert share_for_gain(points, 0.08) == pytest.approx(0.5)
    assert share_for_gain(points, 0.1) is None  # no share measured reaches it
    assert share_for_gain(list(reversed(points)), 0.02) == pytest.approx(0.85)  # any order
    assert share_for_gain([(1.0, 0.03), (0.8, 0.05)], 0.02) == 1.0  # already at the stock time
    assert share_for_gain([], 0.02) is None


def test_factors_are_shares_of_the_model_time():
    assert parse_factors("0.8,1,0.8,0.52") == [1.0, 0.8, 0.52]
    for bad in ("1,x", "0,0.5", "1.2", ""):
        with pytest.raises(ValueError, match="--factors"):
            parse_factors(bad)


def test_a_given_ciia_share_is_the_profiles_factor():
    profile = with_ciia(resolve_edge_profile("agx-xavier"), "0.85")
    assert profile.ciia_factor == 0.85
    assert profile.latency_ms(accelerated=True) == pytest.approx(0.85 * 190.0)
    assert profile.latency_ms(accelerated=False) == pytest.approx(190.0)
    for bad, words in (("1.5", "in (0, 1]"), ("0", "in (0, 1]"), ("fast", "'paper'")):
        with pytest.raises(ValueError, match=words.replace("(", r"\(").replace(")", r"\)")):
            with_ciia(resolve_edge_profile("agx-xavier"), bad)


def test_a_bad_flag_is_one_line_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "sweep.json"
    assert main(["--networks", "lte,carrier-pigeon", "--json", str(out)]) == 2
    assert main(["--systems", "edgeis-old-default", "--json", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2
    assert "unknown network profile 'carrier-pigeon'" in err[0]
    assert "edgeis-old-default run the stock model" in err[1]
    assert not out.exists()


def test_a_shorter_model_time_answers_sooner_and_the_sweep_says_what_share_a_gain_needs(tmp_path):
    out = tmp_path / "sweep.json"
    done = subprocess.run(
        [sys.executable, "-m", "edgeis.evaluation.ciia_sweep", "--networks", "wifi-5ghz",
         "--factors", "1,0.5", "--systems", "edgeis-best-effort", "--seconds", "2",
         "--seeds", "1", "--gain", "0.0", "--json", str(out)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    (entry,) = json.loads(out.read_text())["sweep"]
    (system,) = entry["systems"]
    slow, fast = system["points"]
    assert (slow["factor"], fast["factor"]) == (1.0, 0.5)
    assert fast["rtt_ms_p50"] < slow["rtt_ms_p50"] - 50.0  # 95 ms less of model time
    assert fast["gain"] == pytest.approx(fast["mean_iou"] - entry["reference"]["mean_iou"])
    gains = [(p["factor"], p["gain"]) for p in system["points"]]
    assert system["share_for_gain"] == share_for_gain(gains, 0.0)
