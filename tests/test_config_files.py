"""The shipped deploy/ configuration files load, and bad keys are refused with their names."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from edgeis.client.config import client_config_from_mapping, load_client_config
from edgeis.server.config import load_server_config, server_config_from_mapping

DEPLOY = Path(__file__).resolve().parents[1] / "deploy"


def test_deploy_server_config_loads():
    config = load_server_config(DEPLOY / "server.toml")
    assert config.server_id == "edge-0" and config.max_batch == 4
    assert config.zenoh.listen == ("tcp/0.0.0.0:7447",)
    assert config.segmenter.name == "maskrcnn" and config.segmenter.weights is None  # bundled
    assert config.segmenter.accelerate


def test_acceleration_is_on_unless_turned_off():
    from edgeis.demo import add_demo_arguments
    from edgeis.server.daemon import build_parser, config_from_args

    parser = build_parser()
    assert config_from_args(parser.parse_args([])).segmenter.accelerate
    assert not config_from_args(parser.parse_args(["--no-accelerate"])).segmenter.accelerate
    assert not server_config_from_mapping({"segmenter": {"accelerate": False}}).segmenter.accelerate
    demo = argparse.ArgumentParser()
    add_demo_arguments(demo)
    assert demo.parse_args([]).accelerate and not demo.parse_args(["--no-accelerate"]).accelerate


def test_deploy_client_config_loads():
    config = load_client_config(DEPLOY / "client.toml")
    assert config.zenoh.mode == "peer" and not config.zenoh.gossip_scouting
    assert config.tracker == "edgeis"


def test_unknown_keys_are_named():
    with pytest.raises(ValueError, match="max_batchh"):
        server_config_from_mapping({"max_batchh": 3})
    with pytest.raises(ValueError, match="weight"):
        server_config_from_mapping({"segmenter": {"weight": "x"}})
    with pytest.raises(
        ValueError, match=r"\[segmenter\] name must be one of 'oracle', 'maskrcnn', got 'maskrnn'"
    ):
        server_config_from_mapping({"segmenter": {"name": "maskrnn"}})
    with pytest.raises(ValueError, match="colour"):
        client_config_from_mapping({"colour": 1})


def test_bad_model_resize_is_named():
    with pytest.raises(ValueError, match=r"\[segmenter\] min_size must be >= 64, got 10"):
        server_config_from_mapping({"segmenter": {"min_size": 10}})
    with pytest.raises(ValueError, match="max_size 200 is below min_size 256"):
        server_config_from_mapping({"segmenter": {"min_size": 256, "max_size": 200}})


def test_limits_a_hello_reply_cannot_carry_are_refused_at_start():
    with pytest.raises(ValueError, match=r"max_image_width must be 1\.\.8192, got 10000"):
        server_config_from_mapping({"max_image_width": 10000})
    with pytest.raises(ValueError, match=r"max_batch must be 1\.\.4096"):
        server_config_from_mapping({"max_batch": 5000})


def test_trace_path_comes_from_toml_or_the_flag():
    from edgeis.client.app import build_parser, config_from_args

    assert client_config_from_mapping({"trace": "run.jsonl"}).trace == Path("run.jsonl")
    args = build_parser().parse_args(["--trace", "t.jsonl"])
    assert config_from_args(args).trace == Path("t.jsonl")
    assert config_from_args(build_parser().parse_args([])).trace is None


def test_a_value_of_the_wrong_type_is_a_clear_error_naming_the_file(tmp_path):
    from edgeis.client.config import load_client_config
    from edgeis.server.config import load_server_config

    server = tmp_path / "server.toml"
    server.write_text('max_batch = "four"\n')
    with pytest.raises(ValueError, match=r"server\.toml: max_batch must be an integer, got 'four'"):
        load_server_config(server)
    client = tmp_path / "client.toml"
    client.write_text('[encoding]\ntile_size = "big"\n')
    with pytest.raises(
        ValueError, match=r"client\.toml: \[encoding\] tile_size must be an integer"
    ):
        load_client_config(client)
