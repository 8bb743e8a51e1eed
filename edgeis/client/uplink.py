"""What a device has seen of its uplink, and whether its frames should go at the model's size.

A frame scaled down to the server model's input size carries about half the bytes of the
captured one, and the model finds a little less on it (its JPEG artefacts reach the model
unaveraged; docs/design-notes.md). That trade pays where the uplink, not the edge, sets how old
a result is: when a captured frame takes longer to go up than the model takes on it.
``UplinkMeter`` estimates both from the replies a device gets, without a clock of its own:

* the uplink's rate, bytes a millisecond: each reply's round trip less the time the server says
  it held the request (``ServerTimings``: queued, decoded, run, encoded) is the time the request
  and its reply spent on the network; the request's bytes over that time is a low estimate of
  the rate (the reply and the link's latency count as upload time);
* what a captured frame weighs: the request's bytes times the captured frame's pixels over the
  pixels it sent (a coded frame's size grows about as its pixels);
* the model's time on a frame: the reply's ``model_ms``.

Each is a running mean (``SMOOTHING`` of each new reply). ``sends_small`` is True while a
captured frame's estimated upload time exceeds ``RATIO`` x the model's time; the estimates from
small frames carry on (the same rate, the weight scaled up), so the decision can go back to the
captured size when the link recovers. Before the first reply it is False: the first frame goes as
captured.
"""

from __future__ import annotations

from dataclasses import dataclass

SMOOTHING = 0.3
"""Weight of the newest reply in each running mean."""
RATIO = 1.0
"""Frames go small while a captured frame's upload would take longer than this many model calls."""


@dataclass
class UplinkMeter:
    """Running estimates of the uplink's rate, a captured frame's bytes and the model's time."""

    rate_bytes_per_ms: float | None = None
    captured_bytes: float | None = None
    model_ms: float | None = None

    def observe(
        self,
        *,
        rtt_ms: float,
        server_ms: float,
        model_ms: float,
        bytes_up: int,
        sent_pixels: int,
        captured_pixels: int,
    ) -> None:
        """One answered request: its round trip, the server's time on it and the model's (ms,
        ``ServerTimings``), its bytes up and the pixels it sent against the captured frame's.
        A reply whose network time is not positive (clocks of another scale, an on-device
        result) says nothing of the uplink and is ignored."""
        network_ms = rtt_ms - server_ms
        if network_ms <= 0 or bytes_up <= 0 or sent_pixels <= 0:
            return
        self.rate_bytes_per_ms = _mean(self.rate_bytes_per_ms, bytes_up / network_ms)
        self.captured_bytes = _mean(self.captured_bytes, bytes_up * captured_pixels / sent_pixels)
        if model_ms > 0:
            self.model_ms = _mean(self.model_ms, model_ms)

    @property
    def captured_upload_ms(self) -> float | None:
        """Estimated upload time of a captured frame, ms; None before the first reply."""
        if self.rate_bytes_per_ms is None or self.captured_bytes is None:
            return None
        return self.captured_bytes / self.rate_bytes_per_ms

    @property
    def sends_small(self) -> bool:
        """Whether frames should go at the model's input size now."""
        upload_ms = self.captured_upload_ms
        if upload_ms is None or self.model_ms is None:
            return False
        return upload_ms > RATIO * self.model_ms


def _mean(current: float | None, sample: float) -> float:
    return sample if current is None else current + SMOOTHING * (sample - current)
