"""Config files are checked key by key against the dataclasses' types; errors name file and key."""

from __future__ import annotations

from pathlib import Path

import pytest

from edgeis.client.config import ClientConfig, load_client_config
from edgeis.configfile import ConfigError, describe_type, read_toml
from edgeis.configspec import default_text
from edgeis.server.config import ServerConfig, load_server_config

SERVER_CASES = [
    ("max_batch = 2.5", r"max_batch must be an integer, got 2\.5 \(float\)"),
    ("queue_capacity = true", r"queue_capacity must be an integer, got true \(boolean\)"),
    ('max_batch = "4"', r"max_batch must be an integer, got '4' \(string\)"),
    ('max_wait_ms = "5"', r"max_wait_ms must be a number, got '5'"),
    ('[segmenter]\nmin_size = "a"', r"\[segmenter\] min_size must be an integer"),
    ("[segmenter]\nhalf = 1", r"\[segmenter\] half must be a boolean, got 1 \(integer\)"),
    ('[zenoh]\nmode = "hub"', r"\[zenoh\] mode must be one of 'peer', 'client', 'router'"),
    ('[zenoh]\nlisten = "tcp/0.0.0.0:7447"', r"\[zenoh\] listen must be an array of strings"),
    ("[zenoh]\nreconnect_ms = [1]", r"\[zenoh\] reconnect_ms must be an array of 2 integer"),
    ("[zenoh.tls]\nroot_ca = 3", r"\[zenoh\.tls\] root_ca must be a path \(string\), got 3"),
    ("allowed_source_refs = [1]", r"allowed_source_refs must be an array of strings"),
    ("max_batchh = 3", r"unknown key\(s\) max_batchh; known: server_id, "),
    ("max_batch = 0", r"max_batch must be 1\.\.4096, got 0"),  # a range error from the dataclass
    ("x = [", r"not valid TOML"),
]


@pytest.mark.parametrize(("text", "message"), SERVER_CASES)
def test_server_config_refuses_wrong_values_naming_file_and_key(tmp_path, text, message):
    path = tmp_path / "server.toml"
    path.write_text(text + "\n")
    with pytest.raises(ConfigError, match=r"^" + str(path).replace(".", r"\.") + ": " + message):
        load_server_config(path)


CLIENT_CASES = [
    ('[encoding]\ntile_size = "big"', r"\[encoding\] tile_size must be an integer"),
    ('[keyframe]\nrefresh_s = "2"', r"\[keyframe\] refresh_s must be a number"),
    ("preload = 1", r"preload must be a boolean"),
    ("fps = false", r"fps must be a number, got false"),
    ("[on_device]\nname = 3", r"\[on_device\] name must be a string"),
    ("jpeg_quality = 101", r"jpeg_quality must be 1\.\.100, got 101"),
]


@pytest.mark.parametrize(("text", "message"), CLIENT_CASES)
def test_client_config_refuses_wrong_values_naming_file_and_key(tmp_path, text, message):
    path = tmp_path / "client.toml"
    path.write_text(text + "\n")
    with pytest.raises(ConfigError, match=message) as caught:
        load_client_config(path)
    assert str(caught.value).startswith(f"{path}: ")
    assert "\n" not in str(caught.value)


def test_good_values_of_every_kind_load(tmp_path):
    path = tmp_path / "server.toml"
    path.write_text(
        'max_wait_ms = 2\nrate_limit_per_s = 0\nallowed_source_refs = ["synthetic:"]\n'
        '[zenoh]\nmode = "peer"\nreconnect_ms = [100, 200]\n[segmenter]\nweights = "w.pt"\n'
    )
    config = load_server_config(path)
    assert config.max_wait_ms == 2.0 and config.rate_limit_per_s is None
    assert config.zenoh.reconnect_ms == (100, 200)
    assert config.segmenter.weights == Path("w.pt")


def test_missing_file_is_named(tmp_path):
    with pytest.raises(ConfigError, match=r"nope\.toml: cannot read"):
        read_toml(tmp_path / "nope.toml")


def test_type_words_and_help_defaults():
    assert describe_type(int) == "an integer"
    assert describe_type(float | None, note_optional=True) == "a number (optional)"
    assert describe_type(tuple[str, ...]) == "an array of strings"
    assert default_text(ServerConfig, "max_batch") == "(default: 4)"
    assert default_text(ClientConfig, "server_wait_s") == "(default: 10.0 s)"
    assert default_text(ClientConfig, "png_dir") == "(default: none)"
    assert default_text(ClientConfig, "server_id") == "(default: choose by liveliness and load)"


def test_a_corrupt_checkpoint_is_a_value_error_naming_the_file(tmp_path):
    from edgeis.server.segmenters.maskrcnn import read_checkpoint

    for name, data in (("junk.pt", b"\x80\x04junk" * 50), ("empty.pt", b"")):
        path = tmp_path / name
        path.write_bytes(data)
        with pytest.raises(ValueError, match=rf"{name} is not a readable torch checkpoint"):
            read_checkpoint(path, None)
