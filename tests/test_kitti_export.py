"""A source with true camera poses written as a KITTI odometry folder (``kitti_export``)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from edgeis.datasets import KittiSource, SyntheticSource
from edgeis.datasets.kitti_export import main as export_main
from edgeis.datasets.kitti_export import write_kitti


def test_a_synthetic_scene_written_as_kitti_reads_back_with_its_poses(tmp_path: Path) -> None:
    source = SyntheticSource("easy", seed=0, frames=12)
    assert write_kitti(source, tmp_path, frames=4, step=3) == 4
    kitti = KittiSource(tmp_path)
    assert len(kitti) == 4
    assert kitti.intrinsics == source.intrinsics
    first = source.T_cw(0)
    for number, index in enumerate((0, 3, 6, 9)):
        truth = kitti.frame(number).truth
        assert truth is not None and truth.T_cw is not None
        # KITTI's world is the first camera: T_cw(kitti) = T_cw(source) T_wc0(source).
        np.testing.assert_allclose(truth.T_cw, source.T_cw(index) @ np.linalg.inv(first),
                                   atol=1e-7)  # fmt: skip
        grey = cv2.cvtColor(source.frame(index).image, cv2.COLOR_BGR2GRAY)
        assert np.array_equal(kitti.frame(number).image[:, :, 0], grey)


def test_kitti_export_refuses_bad_input(tmp_path: Path, capsys) -> None:
    source = SyntheticSource("easy", seed=0, frames=3)
    with pytest.raises(ValueError, match="step must be >= 1, got 0"):
        write_kitti(source, tmp_path, step=0)
    with pytest.raises(ValueError, match="frames must be >= 1, got 0"):
        write_kitti(source, tmp_path, frames=0)
    assert export_main(["synthetic:easy:frames=2", str(tmp_path / "cli")]) == 0
    assert len(KittiSource(tmp_path / "cli")) == 2
    # A folder already written is not mixed with a new sequence; the command says so in a line.
    assert export_main(["synthetic:easy:frames=3", str(tmp_path / "cli")]) == 2
    assert export_main(["synthetic:nope", str(tmp_path / "other")]) == 2
    errors = capsys.readouterr().err.splitlines()
    assert len(errors) == 2 and "is not empty" in errors[0] and "nope" in errors[1]
    assert len(KittiSource(tmp_path / "cli")) == 2
