"""A Mask R-CNN's input resize (torchvision's ``GeneralizedRCNNTransform``): the short side it
scales a frame to and the limit on the long side, in pixels."""

from __future__ import annotations

import math

MIN_RESIZE_PX = 64  # the smallest resize (short or long side) a Mask R-CNN may be run at


def scaled_long_side(min_size: int, max_size: int, short_side: int) -> int:
    """The long side limit for a ``short_side`` resize, in the proportion ``max_size`` bears to
    ``min_size`` (rounded up, pixels)."""
    return math.ceil(short_side * max_size / min_size)
