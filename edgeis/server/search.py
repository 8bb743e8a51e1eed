"""When a request gets a full-frame search although its device sent priors (paper IV, kept safe).

Contour-instructed inference (``edgeis.server.models.accelerated``) places anchors and keeps RoIs
only around the regions a request names: its priors (objects the device transferred) and its
new-content boxes, with the frame's border strips where objects come into view
(``AccelerationConfig.border_share``). An object the model missed once, inside the frame and
outside every region, would then never be searched again. So a request's regions are dropped,
and the stock model searches the whole frame, when any of these holds
(``FullSearchPolicy.reason`` names the first):

* ``asked``: the device asks for it: it sent no region at all, or a new-content box that covers
  the frame (``InferRequest.asks_full_search``; a device does so on its first frame and after it
  lost tracking);
* ``coverage``: the regions cover less than ``min_coverage`` of the frame: the device knows
  too little of it for the regions to be trusted;
* ``periodic``: the client's last ``every - 1`` requests were all searched in their regions only,
  so at least every ``every``-th request of a client is a full search.

The policy is a plain object without I/O; it keeps one counter per client id (the most recently
seen ``max_clients`` of them).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from edgeis.protocol import InferRequest

ASKED = "asked"
COVERAGE = "coverage"
PERIODIC = "periodic"
REASONS = (ASKED, COVERAGE, PERIODIC)

COVERAGE_CELL_PX = 8
"""Regions are rasterised on a grid of this many pixels to measure their union's area."""


@dataclass(frozen=True, kw_only=True)
class FullSearchConfig:
    """every: at least every ``every``-th request of a client is a full search (0: only when
    asked or for coverage). min_coverage: share (0..1) of the frame the regions must cover for
    a region-only search (0: any). max_clients: client counters kept (least recent dropped)."""

    every: int = 4
    min_coverage: float = 0.0
    max_clients: int = 4096

    def __post_init__(self) -> None:
        if self.every < 0 or self.every == 1:
            raise ValueError(
                f"full-search every must be 0 (off) or >= 2 (1 would never accelerate),"
                f" got {self.every}"
            )
        if not 0.0 <= self.min_coverage <= 1.0:
            raise ValueError(f"full-search min_coverage must be 0..1, got {self.min_coverage}")
        if self.max_clients < 1:
            raise ValueError(f"full-search max_clients must be >= 1, got {self.max_clients}")


def region_coverage(
    boxes: Sequence[tuple[float, float, float, float]], width: int, height: int
) -> float:
    """Share (0..1) of a ``width`` x ``height`` frame covered by the union of ``boxes``
    (x0, y0, x1, y1 pixels), measured on a COVERAGE_CELL_PX grid (a cell counts when a box
    touches it)."""
    rows, cols = -(-height // COVERAGE_CELL_PX), -(-width // COVERAGE_CELL_PX)
    covered = np.zeros((rows, cols), dtype=bool)
    for x0, y0, x1, y1 in boxes:
        c0, r0 = max(0, int(x0 // COVERAGE_CELL_PX)), max(0, int(y0 // COVERAGE_CELL_PX))
        c1 = min(cols, int(-(-x1 // COVERAGE_CELL_PX)))
        r1 = min(rows, int(-(-y1 // COVERAGE_CELL_PX)))
        covered[r0:r1, c0:c1] = True
    return float(covered.mean())


class FullSearchPolicy:
    """Decides, request by request, whether the model searches the whole frame (see the module
    docstring). ``reason`` is called once per request, in the order the model serves them."""

    def __init__(self, config: FullSearchConfig) -> None:
        self.config = config
        self._since_full: OrderedDict[str, int] = OrderedDict()  # client -> region-only in a row

    def reason(self, request: InferRequest) -> str | None:
        """Why ``request`` gets a full-frame search (one of REASONS), or None: its regions only."""
        why = self._why(request)
        client = request.client_id
        self._since_full[client] = 0 if why is not None else self._since_full.get(client, 0) + 1
        self._since_full.move_to_end(client)
        while len(self._since_full) > self.config.max_clients:
            self._since_full.popitem(last=False)
        return why

    def _why(self, request: InferRequest) -> str | None:
        if request.asks_full_search():
            return ASKED
        if self.config.min_coverage > 0:
            boxes = [p.box for p in request.priors] + list(request.new_content_boxes)
            width, height = request.image.width, request.image.height
            if region_coverage(boxes, width, height) < self.config.min_coverage:
                return COVERAGE
        every = self.config.every
        if every and self._since_full.get(request.client_id, 0) >= every - 1:
            return PERIODIC
        return None
