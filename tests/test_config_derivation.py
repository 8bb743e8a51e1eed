"""Each config field is declared once; its TOML key, flag, bounds and reference entry follow.

For every field the server and the device declare, these check that a TOML key and a flag reach
it, and that a value out of its bounds gets the same words from the file as from the flag.
"""

from __future__ import annotations

import dataclasses
import typing
from pathlib import Path

import pytest

from edgeis.client import app as client_app
from edgeis.client.config import ClientConfig, load_client_config
from edgeis.configfile import ConfigError, _optional_inner
from edgeis.configflags import Flag, flags
from edgeis.configspec import check_settings, problem, setting, spec_of
from edgeis.server import daemon
from edgeis.server.config import ServerConfig, load_server_config

PROGRAMS = [
    (ServerConfig, daemon.build_parser, daemon.config_from_args, load_server_config),
    (ClientConfig, client_app.build_parser, client_app.config_from_args, load_client_config),
]
IDS = ["server", "client"]


def leaf_paths(cls: type, path: str = "") -> list[str]:
    """Dotted paths of the fields of ``cls`` and its nested tables that declare a flag."""
    paths = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        spec = spec_of(f)
        assert spec is not None, f"{cls.__name__}.{f.name} is not declared with setting()"
        if spec.flag is None:
            continue
        dotted = f"{path}.{f.name}" if path else f.name
        inner = _optional_inner(hints[f.name])
        paths += leaf_paths(inner, dotted) if dataclasses.is_dataclass(inner) else [dotted]
    return paths


def toml_text(path: str, value: object) -> str:
    """A TOML document setting the dotted ``path`` to ``value``."""
    table, _, key = path.rpartition(".")
    if isinstance(value, bool):
        shown = "true" if value else "false"
    else:
        shown = f'"{value}"' if isinstance(value, str) else repr(value)
    return (f"[{table}]\n" if table else "") + f"{key} = {shown}\n"


def out_of_bounds(flag: Flag) -> list[object]:
    """Values the field refuses: past each bound it declares, and a choice it does not list."""
    spec = spec_of(flag.field)
    assert spec is not None
    kind = _optional_inner(flag.hint)
    values: list[object] = []
    if spec.choices is not None:
        values.append("no-such-choice" if kind is str else max(spec.choices) + 1)
    step = 1 if kind is int else 0.5
    if spec.min is not None:
        values.append(kind(spec.min - step))
    if spec.max is not None:
        values.append(kind(spec.max + step))
    if spec.above is not None:
        values.append(kind(spec.above) if not spec.zero_is_none else kind(spec.above - step))
    return values


@pytest.mark.parametrize(("cls", "parser", "_apply", "_load"), PROGRAMS, ids=IDS)
def test_every_field_has_one_flag(cls, parser, _apply, _load):
    derived = {flag.path: flag.option for flag in flags(cls)}
    assert sorted(derived) == sorted(leaf_paths(cls))
    assert len(set(derived.values())) == len(derived)  # no two fields share a flag
    options = {o for action in parser()._actions for o in action.option_strings}
    missing = sorted(o for o in derived.values() if o not in options)
    assert not missing


@pytest.mark.parametrize(("cls", "parser", "from_args", "load"), PROGRAMS, ids=IDS)
def test_every_field_is_reached_by_its_key_and_by_its_flag(tmp_path, cls, parser, from_args,
                                                           load):  # fmt: skip
    for flag in flags(cls):
        if flag.path.startswith("on_device."):
            continue  # an optional table: tested below
        value = _other_value(flag)
        file = tmp_path / "config.toml"
        file.write_text(toml_text(flag.path, value))
        from_file = _get(load(file), flag.path)
        argv = _argv(flag, value)
        from_flag = _get(from_args(parser().parse_args(argv)), flag.path)
        assert from_file == from_flag == _typed(flag, value), flag.path


@pytest.mark.parametrize(("cls", "parser", "from_args", "load"), PROGRAMS, ids=IDS)
def test_a_bound_broken_from_the_file_or_the_flag_gets_the_same_words(tmp_path, cls, parser,
                                                                      from_args, load):  # fmt: skip
    checked = 0
    for flag in flags(cls):
        for value in out_of_bounds(flag):
            reason = problem(flag.field, _typed(flag, value))
            assert reason is not None, (flag.path, value)
            file = tmp_path / "config.toml"
            file.write_text(toml_text(flag.path, value))
            with pytest.raises(ConfigError) as from_file:
                load(file)
            assert str(from_file.value).endswith(reason), (flag.path, str(from_file.value))
            assert str(from_file.value).startswith(f"{file}: ")
            if spec_of(flag.field).choices is not None:
                continue  # argparse refuses an unlisted choice itself
            args = parser().parse_args(_argv(flag, value))
            if flag.path.startswith("on_device.") and flag.option != "--on-device":
                args = parser().parse_args([*_argv(flag, value), "--on-device", "oracle"])
            with pytest.raises(ValueError) as from_flag:
                from_args(args)
            assert str(from_flag.value) == f"{flag.option}: {reason}", flag.path
            checked += 1
    assert checked >= 10


def test_an_optional_table_is_started_only_by_its_own_flag():
    parser = client_app.build_parser()
    config = client_app.config_from_args(parser.parse_args(["--on-device", "oracle",
                                                            "--on-device-ms", "40"]))  # fmt: skip
    assert config.on_device.name == "oracle" and config.on_device.oracle_per_image_ms == 40.0
    assert client_app.config_from_args(parser.parse_args([])).on_device is None
    with pytest.raises(
        ValueError, match=r"--on-device-ms needs --on-device, or a table \[on_device\]"
    ):
        client_app.config_from_args(parser.parse_args(["--on-device-ms", "40"]))


def test_zero_turns_a_limit_off_from_the_file_and_the_flag(tmp_path):
    file = tmp_path / "server.toml"
    file.write_text("rate_limit_per_s = 0\n")
    assert load_server_config(file).rate_limit_per_s is None
    args = daemon.build_parser().parse_args(["--rate-limit", "0"])
    assert daemon.config_from_args(args).rate_limit_per_s is None
    with pytest.raises(ValueError, match="rate_limit_per_s must be > 0, got 0"):
        ServerConfig(rate_limit_per_s=0)  # in code, None says "no limit"


def test_a_flag_left_out_keeps_the_file_value(tmp_path):
    file = tmp_path / "server.toml"
    file.write_text("max_batch = 2\n[segmenter.acceleration.roi_pruning]\nknown_top_k = 9\n")
    args = daemon.build_parser().parse_args(["--config", str(file), "--max-wait-ms", "1"])
    config = daemon.config_from_args(args)
    assert config.max_batch == 2 and config.max_wait_ms == 1.0
    assert config.segmenter.acceleration.roi_pruning.known_top_k == 9


def test_check_settings_names_the_field_and_its_bounds():
    @dataclasses.dataclass(frozen=True)
    class Example:
        count: int = setting(1, min=1, max=5, help="how many")
        rate: float = setting(1.0, above=0, help="how fast")
        kind: str = setting("a", choices=("a", "b"), help="which")

        def __post_init__(self) -> None:
            check_settings(self)

    with pytest.raises(ValueError, match=r"^count must be 1\.\.5, got 6$"):
        Example(count=6)
    with pytest.raises(ValueError, match=r"^rate must be > 0, got 0$"):
        Example(rate=0)
    with pytest.raises(ValueError, match=r"^kind must be one of 'a', 'b', got 'c'$"):
        Example(kind="c")
    assert Example(count=5, rate=0.1, kind="b").count == 5


def _get(config: object, path: str) -> object:
    for part in path.split("."):
        config = getattr(config, part)
    return config


def _typed(flag: Flag, value: object) -> object:
    kind = _optional_inner(flag.hint)
    if isinstance(value, list):
        return tuple(value)
    if kind is Path:
        return Path(value)
    return float(value) if kind is float else value


def _argv(flag: Flag, value: object) -> list[str]:
    if isinstance(value, bool):
        return [flag.option if value else "--no-" + flag.option[2:]]
    if isinstance(value, list) and typing.get_args(_optional_inner(flag.hint))[-1] is not Ellipsis:
        return [flag.option, *(str(item) for item in value)]
    if isinstance(value, list):
        return [part for item in value for part in (flag.option, str(item))]
    return [flag.option, str(value)]


def _other_value(flag: Flag) -> object:
    """A valid value of the flag's field other than its default."""
    spec = spec_of(flag.field)
    kind = _optional_inner(flag.hint)
    if spec.choices is not None:
        return next(c for c in spec.choices if c != flag.default)
    if kind is bool:
        return not flag.default
    if typing.get_origin(kind) is tuple and typing.get_args(kind)[-1] is Ellipsis:
        return ["x:", "y:"]
    if typing.get_origin(kind) is tuple:
        return [item + 1 for item in flag.default]
    if kind is str:
        return "other-1"
    if kind is Path:
        return "some/file"
    low = max(v for v in (spec.min, spec.above, 0) if v is not None)
    candidate = flag.default * 2 if flag.default else low * 2 or 1
    if spec.max is not None and candidate > spec.max:
        candidate = (low + spec.max) / 2
    return kind(candidate)


def test_the_vo_table_reaches_the_device_tracker(tmp_path):
    from edgeis.camera import CameraIntrinsics
    from edgeis.client.pipeline import DevicePipeline, FixedCost

    file = tmp_path / "client.toml"
    file.write_text("[vo]\nhistory = 7\ninit_planar = true\n[vo.features]\ngrid = [4, 3]\n")
    config = load_client_config(file)
    intrinsics = CameraIntrinsics(fx=100, fy=100, cx=64, cy=48, width=128, height=96)
    pipeline = DevicePipeline.from_config(
        config, fps=30.0, source_ref="test:square", intrinsics=intrinsics, cost=FixedCost()
    )
    params = pipeline.tracker.vo.p
    assert params.history == 7 and params.init_planar and params.features.grid == (4, 3)
    assert params.features.target == 400  # a key left out keeps its default
    file.write_text("[vo.features]\nfast_threshold = 0\n")
    with pytest.raises(ConfigError, match=r"\[vo\.features\] fast_threshold must be 1\.\.255"):
        load_client_config(file)
