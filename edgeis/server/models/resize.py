"""A Mask R-CNN's input resize (torchvision's ``GeneralizedRCNNTransform``): the short side it
scales a frame to and the limit on the long side, in pixels."""

from __future__ import annotations

import math

MIN_RESIZE_PX = 64  # the smallest resize (short or long side) a Mask R-CNN may be run at
BUNDLED_INPUT_SIDES = (320, 428)
"""(min_size, max_size) of the bundled checkpoint (its file holds them; a test reads it): what the
ground-truth oracle, which stands for that model, resizes frames to unless told otherwise."""


def scaled_long_side(min_size: int, max_size: int, short_side: int) -> int:
    """The long side limit for a ``short_side`` resize, in the proportion ``max_size`` bears to
    ``min_size`` (rounded up, pixels)."""
    return math.ceil(short_side * max_size / min_size)


def input_sides(min_size: int | None, max_size: int | None) -> tuple[int, int]:
    """(min_size, max_size) of a model standing for the bundled one, either given (None: the
    bundled model's; a short side alone takes the long-side limit in the bundled proportion)."""
    low = min_size or BUNDLED_INPUT_SIDES[0]
    if max_size is not None:
        return low, max_size
    if min_size is None:
        return BUNDLED_INPUT_SIDES
    return low, scaled_long_side(*BUNDLED_INPUT_SIDES, low)
