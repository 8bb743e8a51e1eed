"""Delivery traces: when a link may deliver bytes, read from mahimahi or throughput CSV files.

A :class:`DeliveryTrace` is a sorted list of delivery opportunities, each able to carry
``opportunity_bytes`` bytes, that repeats every ``period_ms`` (the file loops).

Two file formats are read:

* mahimahi (Winstein et al., NSDI 2013): one line per 1500-byte delivery opportunity, the
  line holding its time in integer ms from the start; the loop period is the last line's
  time, as in mahimahi's ``mm-link``.
* per-second throughput CSV ``second,bytes_per_second`` without header (Aydin, Fund,
  Panwar, INFOCOM CNERT 2023): row ``s`` gives the bytes the link carried during second
  ``s``; the bytes are spread evenly over that second as 1500-byte opportunities (a
  remainder carries into the next second) and the period is the number of rows x 1000 ms.
"""

from __future__ import annotations

import bisect
import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path

MAHIMAHI_OPPORTUNITY_BYTES = 1500


@dataclass(frozen=True, kw_only=True)
class DeliveryTrace:
    """Delivery opportunities of one link direction.

    Attributes:
        times_ms: opportunity times in ms from the trace start, non-decreasing, all in
            ``[0, period_ms]``; several may share one time.
        period_ms: the trace repeats with this period (ms, > 0).
        opportunity_bytes: bytes one opportunity can carry.
        source: where the trace came from (a path, or a description), for messages.
    """

    times_ms: tuple[float, ...] = field(repr=False)
    period_ms: float
    opportunity_bytes: int = MAHIMAHI_OPPORTUNITY_BYTES
    source: str = ""

    def __post_init__(self) -> None:
        where = self.source or "trace"
        if not self.times_ms:
            raise ValueError(f"{where}: a delivery trace needs at least one opportunity")
        if self.period_ms <= 0:
            raise ValueError(f"{where}: period_ms = {self.period_ms} must be > 0")
        if self.opportunity_bytes <= 0:
            raise ValueError(f"{where}: opportunity_bytes must be > 0")
        if self.times_ms[0] < 0 or self.times_ms[-1] > self.period_ms:
            raise ValueError(f"{where}: opportunity times must lie in [0, period_ms]")
        if any(b < a for a, b in itertools.pairwise(self.times_ms)):
            raise ValueError(f"{where}: opportunity times must be non-decreasing")

    def __hash__(self) -> int:
        return hash((len(self.times_ms), self.period_ms, self.opportunity_bytes, self.source))

    @property
    def mean_rate_bps(self) -> float:
        """Mean capacity over one period, bit/s."""
        return len(self.times_ms) * self.opportunity_bytes * 8 / (self.period_ms / 1000)

    def opportunity_time_s(self, index: int) -> float:
        """Time (s from trace start) of opportunity ``index`` counted across loops."""
        loop, i = divmod(index, len(self.times_ms))
        return (loop * self.period_ms + self.times_ms[i]) / 1000

    def first_opportunity_at_or_after(self, t_s: float) -> int:
        """Index (across loops) of the first opportunity at time >= ``t_s`` seconds."""
        t_ms = max(t_s, 0.0) * 1000
        loop = math.floor(t_ms / self.period_ms)
        i = bisect.bisect_left(self.times_ms, t_ms - loop * self.period_ms)
        if i == len(self.times_ms):
            loop, i = loop + 1, 0
        return loop * len(self.times_ms) + i

    def starting_at(self, offset_ms: float) -> DeliveryTrace:
        """The same trace played from ``offset_ms`` into its period (wrapping around), so
        devices sharing one recorded trace do not see the same moments at the same time."""
        offset = offset_ms % self.period_ms
        if offset == 0:
            return self
        later = [t - offset for t in self.times_ms if t >= offset]
        earlier = [t - offset + self.period_ms for t in self.times_ms if t < offset]
        return DeliveryTrace(
            times_ms=tuple(later + earlier), period_ms=self.period_ms,
            opportunity_bytes=self.opportunity_bytes,
            source=f"{self.source} from {offset:.0f} ms",
        )  # fmt: skip

    def capacity_bytes(self, start_s: float, end_s: float) -> int:
        """Bytes the opportunities in ``[start_s, end_s)`` can carry."""
        first = self.first_opportunity_at_or_after(start_s)
        stop = self.first_opportunity_at_or_after(end_s)
        return max(stop - first, 0) * self.opportunity_bytes


def load_mahimahi(path: str | Path) -> DeliveryTrace:
    """Read a mahimahi trace: one integer ms timestamp per line, blank lines ignored."""
    path = Path(path)
    times: list[float] = []
    with path.open(encoding="ascii") as lines:
        for number, line in enumerate(lines, start=1):
            text = line.strip()
            if not text:
                continue
            try:
                times.append(float(int(text)))
            except ValueError:
                raise ValueError(
                    f"{path}:{number}: {text!r} is not an integer ms timestamp"
                ) from None
    if not times:
        raise ValueError(f"{path}: empty mahimahi trace")
    period = times[-1] if times[-1] > 0 else 1.0
    return DeliveryTrace(times_ms=tuple(times), period_ms=period, source=str(path))


def load_throughput_csv(
    path: str | Path, *, opportunity_bytes: int = MAHIMAHI_OPPORTUNITY_BYTES
) -> DeliveryTrace:
    """Read a ``second,bytes_per_second`` CSV (no header) into delivery opportunities."""
    path = Path(path)
    rates: list[float] = []
    with path.open(encoding="ascii") as lines:
        for number, line in enumerate(lines, start=1):
            text = line.strip()
            if not text:
                continue
            parts = text.split(",")
            try:
                second, rate = int(parts[0]), float(parts[1])
            except (ValueError, IndexError):
                raise ValueError(
                    f"{path}:{number}: {text!r} is not 'second,bytes_per_second'"
                ) from None
            if second != len(rates) + 1:
                raise ValueError(f"{path}:{number}: second {second}, expected {len(rates) + 1}")
            if rate < 0:
                raise ValueError(f"{path}:{number}: negative throughput {rate}")
            rates.append(rate)
    if not rates:
        raise ValueError(f"{path}: empty throughput trace")
    times: list[float] = []
    carried = 0.0  # bytes of the current second before the next opportunity boundary
    for second, rate in enumerate(rates):
        # Opportunity k of this second completes when carried + rate * f reaches k * size.
        count = math.floor((carried + rate) / opportunity_bytes)
        for k in range(1, count + 1):
            fraction = (k * opportunity_bytes - carried) / rate
            times.append(min((second + fraction) * 1000, len(rates) * 1000.0))
        carried = carried + rate - count * opportunity_bytes
    if not times:
        raise ValueError(f"{path}: the trace carries less than one {opportunity_bytes}-byte packet")
    return DeliveryTrace(
        times_ms=tuple(times),
        period_ms=len(rates) * 1000.0,
        opportunity_bytes=opportunity_bytes,
        source=str(path),
    )


def load_trace(path: str | Path) -> DeliveryTrace:
    """Read a trace, choosing the format by content: a comma means throughput CSV."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"trace file {path} does not exist")
    with path.open(encoding="ascii") as lines:
        first = next((line for line in lines if line.strip()), "")
    return load_throughput_csv(path) if "," in first else load_mahimahi(path)
