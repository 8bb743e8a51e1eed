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
    with pytest.raises(SegmenterError, match=r"^source_ref: cannot be opened$"):
        oracle.prepare("folder:/nowhere/at/all")
    with pytest.raises(SegmenterError, match=r"^source_ref: cannot be opened$"):  # tried again
        oracle.segment([SegmentationTask(image=np.zeros((4, 4, 3), np.uint8), frame_id=0,
                                         source_ref="folder:/nowhere/at/all")])  # fmt: skip


def test_the_servers_oracle_never_opens_a_source_in_segment() -> None:
    oracle = OracleSegmenter(class_names=("background", "box"), open_on_segment=False)
    task = SegmentationTask(image=np.zeros((4, 4, 3), np.uint8), frame_id=0, source_ref=FAST)
    with pytest.raises(SegmenterError, match=r"^source_ref: is not open on this server$"):
        oracle.segment([task])
    assert oracle.cached_bytes == 0  # nothing was opened on the model thread's call


def test_open_sources_stay_within_the_memory_budget() -> None:
    one = oracle_module.footprint_bytes(open_source(FAST))
    assert one > 1_000_000  # a synthetic scene's textures and pyramids
    oracle = OracleSegmenter(class_names=("background", "box"), cache_bytes=int(one * 2.5))
    refs = [f"synthetic:easy:seed={seed}:frames=4" for seed in range(10, 15)]
    for ref in refs:
        oracle.prepare(ref)
        assert oracle.cached_bytes <= int(one * 2.5) * 1.2  # scenes differ a little in size
    task = SegmentationTask(image=np.zeros((4, 4, 3), np.uint8), frame_id=0, source_ref=refs[0])
    oracle._open_on_segment = False
    with pytest.raises(SegmenterError, match="not open"):  # the least recent was closed
        oracle.segment([task])
    tight = OracleSegmenter(class_names=("background", "box"), cache_bytes=one // 2)
    with pytest.raises(SegmenterError, match=r"^source_ref: is over the server's source memory"):
        tight.prepare(FAST)


def test_errors_never_name_the_servers_files(tmp_path) -> None:
    (tmp_path / "empty").mkdir()
    oracle = OracleSegmenter(class_names=("background", "box"))
    details = set()
    for ref in ("folder:~", "folder:/proc/self/cwd", f"folder:{tmp_path}/empty",
                f"folder:{tmp_path}/missing", "video:/etc/passwd"):  # fmt: skip
        with pytest.raises(SegmenterError) as caught:
            oracle.prepare(ref)
        details.add(str(caught.value))
    assert details == {"source_ref: cannot be opened"}  # existing and missing look the same


async def test_a_server_opens_sources_in_its_opener_thread_with_few_waiting(monkeypatch):
    import asyncio

    from edgeis.client.edge import EdgeError, EdgeStub
    from edgeis.encoding.still import StillEncoder
    from edgeis.protocol import InferRequest
    from edgeis.server.config import ServerConfig
    from edgeis.server.service import SegmentationServer
    from edgeis.transport import MemoryNetwork
    from tests.helpers import greet

    threads: list[str] = []

    def open_slowly(ref: str):
        threads.append(threading.current_thread().name)
        time.sleep(0.3)
        return open_source(ref)

    monkeypatch.setattr(oracle_module, "open_source", open_slowly)
    network = MemoryNetwork()
    oracle = OracleSegmenter(class_names=("background", "box"), open_on_segment=False)
    config = ServerConfig(
        server_id="edge-o", rate_limit_per_s=None, allowed_source_refs=("synthetic:",),
        max_inflight_per_client=32,
    )  # fmt: skip
    image = StillEncoder(codec="png").encode(open_source(FAST).frame(0).image)
    async with (
        SegmentationServer(config, oracle, connector=network.open),
        await network.open() as client,
    ):
        await greet(client, "edge-o", "cam")
        stub = EdgeStub(client, timeout_s=10)

        async def ask(seed: int) -> str:
            request = InferRequest(
                client_id="cam", frame_id=0, capture_time_s=0.0, image=image,
                source_ref=f"synthetic:easy:seed={seed}:frames=4",
            )  # fmt: skip
            try:
                await stub.infer("edge-o", request)
            except EdgeError as error:
                return error.detail
            return "OK"

        outcomes = await asyncio.gather(*(ask(seed) for seed in range(20, 30)))
    assert outcomes.count("OK") == 4  # the openings the opener may have waiting
    assert set(outcomes) == {"OK", "source_ref: cannot be taken now, the server is busy"}
    assert set(threads) == {"source_0"}  # never the model worker's, never the loop's


async def test_a_server_whose_oracle_may_open_nothing_says_so_at_start(caplog):
    import logging

    from edgeis.server.config import ServerConfig
    from edgeis.server.service import SegmentationServer
    from edgeis.transport import MemoryNetwork

    caplog.set_level(logging.WARNING, logger="edgeis.server.service")
    oracle = OracleSegmenter(class_names=("background", "box"), open_on_segment=False)
    for allowed, warned in (((), True), (("synthetic:",), False)):
        config = ServerConfig(allowed_source_refs=allowed)
        async with SegmentationServer(config, oracle, connector=MemoryNetwork().open):
            pass
        said = [r for r in caplog.records if "allowed_source_refs" in r.getMessage()]
        assert bool(said) == warned, allowed
        caplog.clear()
