"""What a device has seen of its uplink: whether its frames should go at the model's size, and
whether even such a frame should go at lower qualities.

A frame scaled down to the server model's input size carries about half the bytes of the
captured one, and the model finds a little less on it (its JPEG artefacts reach the model
unaveraged; docs/design-notes.md). That trade pays where the uplink, not the edge, sets how old
a result is: when a captured frame takes longer to go up than the model takes on it.
``UplinkMeter`` estimates both, without a clock of its own:

* the uplink's rate, bytes a millisecond, from the replies: each reply's round trip less the time
  the server says it held the request (``ServerTimings``: queued, decoded, run, encoded) and
  less the link's latency (the round trip of the device's Hello, one small message each way) is
  the time the request and its reply took to go through the link; the request's bytes over that
  time is a slightly low estimate of the rate (the reply's own transfer counts as upload time);
* what a captured frame weighs, from the frames sent: each frame's coded bytes at the configured
  qualities times the captured frame's pixels over the pixels it sent (a coded frame's size
  grows about as its pixels);
* the model's time on a frame: the reply's ``model_ms``.

Each is a running mean (``SMOOTHING`` of each new sample). ``sends_small`` is True while a
captured frame's estimated upload time exceeds ``RATIO`` x the model's time, and before the
link has been measured: a first frame that a thin link holds up for seconds costs the device its
first result, a small one on a fast link costs a little of one result's accuracy. The estimates
from small frames carry on (the same rate, the weight scaled up), so the decision goes back to
the captured size when the link recovers. ``too_slow`` says the same of one coded frame: where
even the small frame takes longer to go up than a model call, the device codes it again at its
thin-link qualities (``EncodingConfig.thin_*``). The weight is always taken at the configured
qualities, so the lower ones never feed back into the decision to use them.
"""

from __future__ import annotations

from dataclasses import dataclass

SMOOTHING = 0.3
"""Weight of the newest sample in each running mean."""
RATIO = 1.0
"""A frame is too slow for the link when its upload would take longer than this many model
calls."""


@dataclass
class UplinkMeter:
    """Running estimates of the uplink's rate, a captured frame's bytes and the model's time."""

    rate_bytes_per_ms: float | None = None
    captured_bytes: float | None = None
    model_ms: float | None = None
    latency_ms: float = 0.0

    def greeted(self, *, rtt_ms: float) -> None:
        """A Hello's round trip, ms: the link's latency (the lowest of those seen, so a Hello
        held up behind other traffic does not raise it)."""
        if rtt_ms > 0 and (self.latency_ms == 0.0 or rtt_ms < self.latency_ms):
            self.latency_ms = rtt_ms

    def observe(self, *, rtt_ms: float, server_ms: float, model_ms: float, bytes_up: int) -> None:
        """One answered request: its round trip, the server's time on it and the model's (ms,
        ``ServerTimings``) and its bytes up. A reply whose time on the network is not positive
        (clocks of another scale, an on-device result) says nothing of the uplink and is
        ignored; one whose time is within the latency shows that the Hello was held up, and
        the latency is dropped (the rate is then read low, as without one)."""
        network_ms = rtt_ms - server_ms
        if network_ms <= 0 or bytes_up <= 0:
            return
        if network_ms <= self.latency_ms:
            self.latency_ms = 0.0
        network_ms -= self.latency_ms
        self.rate_bytes_per_ms = _mean(self.rate_bytes_per_ms, bytes_up / network_ms)
        if model_ms > 0:
            self.model_ms = _mean(self.model_ms, model_ms)

    def weigh(self, *, coded_bytes: int, sent_pixels: int, captured_pixels: int) -> None:
        """A frame about to be sent: its bytes coded at the configured qualities, and the pixels
        it carries against the captured frame's."""
        if coded_bytes <= 0 or sent_pixels <= 0:
            return
        self.captured_bytes = _mean(
            self.captured_bytes, coded_bytes * captured_pixels / sent_pixels
        )

    def upload_ms(self, nbytes: float) -> float | None:
        """Estimated upload time of ``nbytes``, ms; None before the first reply."""
        if self.rate_bytes_per_ms is None:
            return None
        return nbytes / self.rate_bytes_per_ms

    @property
    def captured_upload_ms(self) -> float | None:
        """Estimated upload time of a captured frame, ms; None until both are measured."""
        if self.captured_bytes is None:
            return None
        return self.upload_ms(self.captured_bytes)

    def too_slow(self, nbytes: float) -> bool:
        """Whether ``nbytes`` would take longer to go up than ``RATIO`` model calls (False until
        the link and the model are measured)."""
        upload_ms = self.upload_ms(nbytes)
        if upload_ms is None or self.model_ms is None:
            return False
        return upload_ms > RATIO * self.model_ms

    @property
    def sends_small(self) -> bool:
        """Whether frames should go at the model's input size now."""
        if self.captured_bytes is None or self.rate_bytes_per_ms is None or self.model_ms is None:
            return True
        return self.too_slow(self.captured_bytes)


def _mean(current: float | None, sample: float) -> float:
    return sample if current is None else current + SMOOTHING * (sample - current)
