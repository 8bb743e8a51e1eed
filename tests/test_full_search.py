"""When a request is searched whole although it names regions, and what the device asks for."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from edgeis.protocol import ImagePayload, InferRequest, Prior, full_frame_box
from edgeis.server.inference import BatchInference, InferenceResult
from edgeis.server.search import (
    ASKED,
    COVERAGE,
    PERIODIC,
    FullSearchConfig,
    FullSearchPolicy,
    region_coverage,
)
from tests.test_pipeline import _frame, _pipeline, _reply_for

W, H = 640, 480
RING = np.array([[100, 100], [160, 100], [160, 160], [100, 160]])


def _request(client: str = "d", *, priors: int = 1, boxes=(), frame_id: int = 0) -> InferRequest:
    _, data = cv2.imencode(".jpg", np.zeros((H, W, 3), np.uint8))
    image = ImagePayload(codec="jpeg", width=W, height=H, data=data.tobytes())
    known = tuple(
        Prior(instance_id=i, class_id=1, box=(100.0, 100.0, 160.0, 160.0), rings=(RING,))
        for i in range(priors)
    )
    return InferRequest(
        client_id=client, frame_id=frame_id, capture_time_s=0.0, image=image, priors=known,
        new_content_boxes=tuple(boxes),
    )  # fmt: skip


def test_a_request_without_regions_or_with_a_whole_frame_box_asks_for_a_full_search():
    policy = FullSearchPolicy(FullSearchConfig(every=0))
    assert policy.reason(_request(priors=0)) == ASKED
    assert policy.reason(_request(boxes=[full_frame_box(W, H)])) == ASKED
    assert policy.reason(_request(boxes=[(0.0, 0.0, W - 1.0, H)])) is None  # not all of it
    assert policy.reason(_request()) is None


def test_every_kth_request_of_each_client_is_searched_whole():
    policy = FullSearchPolicy(FullSearchConfig(every=3))
    a = [policy.reason(_request("a")) for _ in range(7)]
    assert a == [None, None, PERIODIC, None, None, PERIODIC, None]
    assert policy.reason(_request("b")) is None  # another client counts on its own
    policy.reason(_request("a", priors=0))  # an asked search restarts the count
    assert [policy.reason(_request("a")) for _ in range(3)] == [None, None, PERIODIC]


def test_regions_covering_too_little_of_the_frame_get_a_full_search():
    policy = FullSearchPolicy(FullSearchConfig(every=0, min_coverage=0.05))
    assert policy.reason(_request()) == COVERAGE  # one 60 x 60 box: 1.2% of the frame
    assert policy.reason(_request(boxes=[(0.0, 0.0, 320.0, 240.0)])) is None  # 25%


def test_region_coverage_counts_overlaps_once_and_clips_to_the_frame():
    assert region_coverage([], W, H) == 0.0
    assert region_coverage([(0, 0, 320, 480)], W, H) == pytest.approx(0.5)
    assert region_coverage([(0, 0, 320, 480), (160, 0, 320, 480)], W, H) == pytest.approx(0.5)
    assert region_coverage([(-50, -50, 2000, 2000)], W, H) == 1.0


def test_bad_settings_are_refused_by_name():
    with pytest.raises(ValueError, match="every must be 0"):
        FullSearchConfig(every=1)
    with pytest.raises(ValueError, match="min_coverage"):
        FullSearchConfig(min_coverage=1.5)


def test_a_client_table_past_its_bound_forgets_the_least_recent_client():
    policy = FullSearchPolicy(FullSearchConfig(every=2, max_clients=1))
    assert policy.reason(_request("a")) is None
    policy.reason(_request("b"))  # "a" is forgotten: its count starts again
    assert policy.reason(_request("a")) is None


def test_the_batch_hands_the_segmenter_no_regions_for_a_full_search():
    seen = []

    class Recording:
        name, class_names = "recording", ("background", "box")
        input_sides = (0, 0)

        def segment(self, tasks):
            seen.extend((len(t.priors), len(t.new_content_boxes)) for t in tasks)
            return [[] for _ in tasks]

    run = BatchInference(
        Recording(), contour_epsilon_px=1.0, full_search=FullSearchPolicy(FullSearchConfig(every=2))
    )
    boxes = [(0.0, 0.0, 8.0, 8.0)]
    results = run([_request(boxes=boxes), _request(boxes=boxes)])
    assert [r.full_search for r in results if isinstance(r, InferenceResult)] == [None, PERIODIC]
    assert seen == [(1, 1), (0, 0)]
    plain = BatchInference(Recording(), contour_epsilon_px=1.0)([_request(boxes=boxes)])
    assert plain[0].full_search is None and seen[-1] == (1, 1)


def test_the_device_marks_its_first_frame_and_a_lost_track_as_new_content_whole():
    pipeline, _ = _pipeline()
    first = pipeline.process(_frame(0))
    pipeline.begin_offload()
    request = pipeline.encode(first, capture_time_s=0.0, now_s=0.0).request
    assert request.new_content_boxes == (full_frame_box(128, 96),) and request.asks_full_search()
    pipeline.accept_reply(first, _reply_for(_frame(0)), request)
    pipeline.end_offload()
    later = pipeline.process(_frame(2))
    assert later.shown  # the object is carried: only its region is asked for
    assert not pipeline.encode(later, capture_time_s=0.0, now_s=0.0).request.asks_full_search()
    lost = type(later)(frame=later.frame, shown=[], signals=later.signals)
    assert pipeline.encode(lost, capture_time_s=0.0, now_s=0.0).request.asks_full_search()
