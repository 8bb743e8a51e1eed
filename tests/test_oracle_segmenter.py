"""The ground-truth oracle segmenter: sources opened outside the model worker's way."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from edgeis.datasets import open_source
from edgeis.server.segmenters import SegmentationTask, SegmenterError
from edgeis.server.segmenters import oracle as oracle_module
from edgeis.server.segmenters.oracle import OracleSegmenter

FAST, SLOW = "synthetic:easy:seed=3:frames=4", "synthetic:easy:seed=4:frames=4"


def test_a_slow_opening_holds_up_only_its_own_source(monkeypatch) -> None:
    opened: list[str] = []
    release = threading.Event()

    def open_slowly(ref: str):
        opened.append(ref)
        if ref == SLOW:
            assert release.wait(10.0), "the test never released the slow opening"
        return open_source(ref)

    monkeypatch.setattr(oracle_module, "open_source", open_slowly)
    oracle = OracleSegmenter(class_names=("background", "box", "cylinder", "pipe", "tank"))
    oracle.prepare(FAST)
    image = open_source(FAST).frame(1).image
    slow = threading.Thread(target=oracle.prepare, args=(SLOW,))
    slow.start()
    while SLOW not in opened:  # the slow source is being opened now
        time.sleep(0.01)
    (found,) = oracle.segment([SegmentationTask(image=image, frame_id=1, source_ref=FAST)])
    assert slow.is_alive()  # segment() returned while the slow opening still blocks
    assert found and all(d.mask.shape == image.shape[:2] for d in found)
    waiter = threading.Thread(target=oracle.prepare, args=(SLOW,))  # waits, does not reopen
    waiter.start()
    release.set()
    slow.join()
    waiter.join()
    assert opened.count(SLOW) == 1


def test_a_source_that_does_not_open_is_a_segmenter_error() -> None:
    oracle = OracleSegmenter(class_names=("background", "box"))
    with pytest.raises(SegmenterError, match="cannot open"):
        oracle.prepare("folder:/nowhere/at/all")
    with pytest.raises(SegmenterError, match="cannot open"):  # tried again, not stuck
        oracle.segment([SegmentationTask(image=np.zeros((4, 4, 3), np.uint8), frame_id=0,
                                         source_ref="folder:/nowhere/at/all")])  # fmt: skip
