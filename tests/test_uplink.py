"""The uplink meter: when a device's frames should go at the model's input size, and when even
those should go at the thin-link qualities."""

from __future__ import annotations

import pytest

from edgeis.client.uplink import SMOOTHING, UplinkMeter

CAPTURED = 640 * 480
SMALL = 426 * 320


def _answer(meter: UplinkMeter, *, network_ms: float, bytes_up: int, model_ms: float = 100.0):
    server_ms = 40.0 + model_ms  # queued, decoded, encoded and run
    meter.observe(rtt_ms=server_ms + network_ms, server_ms=server_ms, model_ms=model_ms,
                  bytes_up=bytes_up)  # fmt: skip


def _send(meter: UplinkMeter, coded_bytes: int, sent: int = CAPTURED) -> None:
    meter.weigh(coded_bytes=coded_bytes, sent_pixels=sent, captured_pixels=CAPTURED)


def test_before_the_link_is_measured_frames_go_small_and_at_their_qualities():
    meter = UplinkMeter()
    assert meter.captured_upload_ms is None
    assert meter.sends_small
    assert not meter.too_slow(10**9)
    _send(meter, 60_000)  # weighed, but no reply yet
    assert meter.captured_upload_ms is None
    assert meter.sends_small


def test_a_captured_frame_slower_up_than_the_model_sends_frames_small():
    """60 kB in 30 ms (2 kB/ms) against a 100 ms model: captured. 60 kB in 500 ms: small."""
    fast = UplinkMeter()
    _send(fast, 60_000)
    _answer(fast, network_ms=30.0, bytes_up=60_000)
    assert fast.captured_upload_ms == pytest.approx(30.0)
    assert not fast.sends_small
    slow = UplinkMeter()
    _send(slow, 60_000)
    _answer(slow, network_ms=500.0, bytes_up=60_000)
    assert slow.captured_upload_ms == pytest.approx(500.0)
    assert slow.sends_small


def test_a_small_frame_still_slower_up_than_the_model_is_too_slow():
    """120 B/ms against a 100 ms model: 12 kB fits, 20 kB does not."""
    meter = UplinkMeter()
    _answer(meter, network_ms=500.0, bytes_up=60_000)
    assert meter.upload_ms(12_000) == pytest.approx(100.0)
    assert not meter.too_slow(12_000)
    assert meter.too_slow(20_000)


def test_small_frames_keep_estimating_the_captured_one_so_a_recovered_link_goes_back():
    """A small frame's bytes count for the captured frame scaled by the pixels; once the link
    is fast again the meter goes back to captured frames within a few replies."""
    meter = UplinkMeter()
    _send(meter, 60_000)
    _answer(meter, network_ms=500.0, bytes_up=60_000)
    assert meter.sends_small
    small_bytes = round(60_000 * SMALL / CAPTURED)
    _send(meter, small_bytes, sent=SMALL)
    _answer(meter, network_ms=280.0, bytes_up=small_bytes)
    assert meter.captured_bytes == pytest.approx(60_000)
    assert meter.sends_small  # still a slow link
    replies = 0
    while meter.sends_small:
        _send(meter, small_bytes, sent=SMALL)
        _answer(meter, network_ms=15.0, bytes_up=small_bytes)
        replies += 1
    assert 1 <= replies <= 6
    assert meter.rate_bytes_per_ms is not None and meter.rate_bytes_per_ms > 60_000 / 100.0


def test_each_estimate_is_a_running_mean_of_its_samples():
    meter = UplinkMeter()
    _answer(meter, network_ms=100.0, bytes_up=10_000, model_ms=100.0)
    _answer(meter, network_ms=100.0, bytes_up=20_000, model_ms=200.0)
    assert meter.rate_bytes_per_ms == pytest.approx(100.0 + SMOOTHING * (200.0 - 100.0))
    assert meter.model_ms == pytest.approx(100.0 + SMOOTHING * 100.0)
    _send(meter, 10_000)
    _send(meter, 20_000, sent=CAPTURED // 2)
    assert meter.captured_bytes == pytest.approx(10_000 + SMOOTHING * (40_000 - 10_000))


@pytest.mark.parametrize(("network_ms", "bytes_up"), [(0.0, 1000), (-5.0, 1000), (20.0, 0)])
def test_a_reply_that_says_nothing_of_the_uplink_is_ignored(network_ms, bytes_up):
    """No network time (an on-device result, a server clock of another scale), no bytes."""
    meter = UplinkMeter()
    _answer(meter, network_ms=network_ms, bytes_up=bytes_up)
    assert meter == UplinkMeter()


@pytest.mark.parametrize(("coded_bytes", "sent"), [(0, CAPTURED), (1000, 0)])
def test_a_frame_without_bytes_or_pixels_weighs_nothing(coded_bytes, sent):
    meter = UplinkMeter()
    _send(meter, coded_bytes, sent=sent)
    assert meter == UplinkMeter()


def test_the_hellos_round_trip_is_taken_out_of_each_replys_time_on_the_link():
    """100 ms of latency (the Hello's round trip): 60 kB in 600 ms on the network is 60 kB in
    500 ms through the link; the lowest Hello round trip seen is the latency."""
    meter = UplinkMeter()
    meter.greeted(rtt_ms=120.0)
    meter.greeted(rtt_ms=100.0)
    meter.greeted(rtt_ms=400.0)  # a Hello held up behind other traffic
    assert meter.latency_ms == 100.0
    _answer(meter, network_ms=600.0, bytes_up=60_000)
    assert meter.rate_bytes_per_ms == pytest.approx(120.0)
    _answer(meter, network_ms=90.0, bytes_up=60_000)  # within the latency: a held-up Hello
    assert meter.latency_ms == 0.0
    assert meter.rate_bytes_per_ms == pytest.approx(120.0 + SMOOTHING * (60_000 / 90.0 - 120.0))
