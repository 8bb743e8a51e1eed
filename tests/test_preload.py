"""PreloadedSource: the first frames of a source, the same frames, kept compactly in memory."""

from __future__ import annotations

import numpy as np
import pytest

from edgeis.datasets import SyntheticSource
from edgeis.datasets.preload import PreloadedSource


def test_preloaded_frames_are_the_source_frames_without_depth() -> None:
    source = SyntheticSource("medium", seed=2, frames=20)
    preloaded = PreloadedSource(source, 6)
    assert len(preloaded) == 6 and preloaded.fps == source.fps and preloaded.ref == source.ref
    for index in (0, 5):
        a, b = source.frame(index), preloaded.frame(index)
        assert np.array_equal(a.image, b.image) and a.time_s == b.time_s
        assert b.truth.instance_map.dtype == np.int32
        assert np.array_equal(a.truth.instance_map, b.truth.instance_map)
        assert dict(a.truth.classes) == dict(b.truth.classes)
        assert np.array_equal(a.truth.T_cw, b.truth.T_cw) and b.truth.depth is None
    with pytest.raises(IndexError, match="out of range"):
        preloaded.frame(6)


def test_preloading_more_frames_than_the_source_has_is_refused() -> None:
    with pytest.raises(ValueError, match="cannot preload 30 frames"):
        PreloadedSource(SyntheticSource("easy", frames=10), 30)


def test_the_client_flag_turns_preloading_on() -> None:
    from edgeis.client.app import build_parser, config_from_args

    parser = build_parser()
    assert config_from_args(parser.parse_args(["--preload"])).preload is True
    assert config_from_args(parser.parse_args([])).preload is False


def test_drawing_on_a_preloaded_frame_leaves_the_stored_one_as_it_was() -> None:
    preloaded = PreloadedSource(SyntheticSource("easy", seed=3), 2)
    first = preloaded.frame(1)
    first.image[:] = 0
    assert first.truth is not None and first.truth.T_cw is not None
    first.truth.T_cw[:] = 0
    again = preloaded.frame(1)
    assert again.image.any() and again.truth is not None and again.truth.T_cw.any()
