"""The uplink meter: when a device's frames should go at the model's input size."""

from __future__ import annotations

import pytest

from edgeis.client.uplink import SMOOTHING, UplinkMeter

CAPTURED = 640 * 480
SMALL = 426 * 320


def _answer(meter: UplinkMeter, *, network_ms: float, bytes_up: int, model_ms: float = 100.0,
            sent: int = CAPTURED) -> None:  # fmt: skip
    server_ms = 40.0 + model_ms  # queued, decoded, encoded and run
    meter.observe(rtt_ms=server_ms + network_ms, server_ms=server_ms, model_ms=model_ms,
                  bytes_up=bytes_up, sent_pixels=sent, captured_pixels=CAPTURED)  # fmt: skip


def test_before_any_reply_frames_go_as_captured():
    meter = UplinkMeter()
    assert meter.captured_upload_ms is None
    assert not meter.sends_small


def test_a_captured_frame_slower_up_than_the_model_sends_frames_small():
    """60 kB in 30 ms (2 kB/ms) against a 100 ms model: captured. 60 kB in 500 ms: small."""
    fast = UplinkMeter()
    _answer(fast, network_ms=30.0, bytes_up=60_000)
    assert fast.captured_upload_ms == pytest.approx(30.0)
    assert not fast.sends_small
    slow = UplinkMeter()
    _answer(slow, network_ms=500.0, bytes_up=60_000)
    assert slow.captured_upload_ms == pytest.approx(500.0)
    assert slow.sends_small


def test_small_frames_keep_estimating_the_captured_one_so_a_recovered_link_goes_back():
    """A small frame's bytes count for the captured frame scaled by the pixels; once the link
    is fast again the meter goes back to captured frames within a few replies."""
    meter = UplinkMeter()
    _answer(meter, network_ms=500.0, bytes_up=60_000)
    assert meter.sends_small
    small_bytes = round(60_000 * SMALL / CAPTURED)
    _answer(meter, network_ms=280.0, bytes_up=small_bytes, sent=SMALL)
    assert meter.captured_bytes == pytest.approx(60_000)
    assert meter.sends_small  # still a slow link
    replies = 0
    while meter.sends_small:
        _answer(meter, network_ms=15.0, bytes_up=small_bytes, sent=SMALL)
        replies += 1
    assert 1 <= replies <= 6
    assert meter.rate_bytes_per_ms is not None and meter.rate_bytes_per_ms > 60_000 / 100.0


def test_each_estimate_is_a_running_mean_of_the_replies():
    meter = UplinkMeter()
    _answer(meter, network_ms=100.0, bytes_up=10_000, model_ms=100.0)
    _answer(meter, network_ms=100.0, bytes_up=20_000, model_ms=200.0)
    assert meter.rate_bytes_per_ms == pytest.approx(100.0 + SMOOTHING * (200.0 - 100.0))
    assert meter.model_ms == pytest.approx(100.0 + SMOOTHING * 100.0)


@pytest.mark.parametrize(
    ("network_ms", "bytes_up", "sent"), [(0.0, 1000, CAPTURED), (-5.0, 1000, CAPTURED),
                                         (20.0, 0, CAPTURED), (20.0, 1000, 0)],
)  # fmt: skip
def test_a_reply_that_says_nothing_of_the_uplink_is_ignored(network_ms, bytes_up, sent):
    """No network time (an on-device result, a server clock of another scale), no bytes."""
    meter = UplinkMeter()
    _answer(meter, network_ms=network_ms, bytes_up=bytes_up, sent=sent)
    assert meter == UplinkMeter()
