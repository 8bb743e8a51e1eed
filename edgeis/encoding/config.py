"""Region-quality encoding settings as data (the ``[encoding]`` table of the client config).

Three quality levels, by tile class: ``high`` for dynamic objects and new content, ``medium`` for
static objects, ``low`` for background (paper V). Still codecs (``jpeg-tiles``, ``webp-tiles``)
take a 1..100 quality per level and may code the background at 1/``low_scale`` resolution; the
``thin_*`` qualities replace those where even a frame at the model's size is slow to go up
(``edgeis.client.uplink``). ``hevc-roi`` codes the frame at ``hevc_crf`` and adds
``hevc_medium_dqp`` / ``hevc_low_dqp`` to the quantiser (QP steps; +6 halves the quantiser's
precision) outside the high tiles.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from edgeis.configspec import check_settings, setting
from edgeis.encoding.partition import DEFAULT_TILE_PX
from edgeis.protocol import TileClass
from edgeis.protocol.limits import MAX_TILE_SIZE, MIN_TILE_SIZE

HIGH, MEDIUM, LOW = 2, 1, 0
"""Quality levels."""

LEVEL_OF_CLASS: dict[int, int] = {
    TileClass.BACKGROUND: LOW,
    TileClass.STATIC_OBJECT: MEDIUM,
    TileClass.DYNAMIC_OBJECT: HIGH,
    TileClass.NEW_CONTENT: HIGH,
}


@dataclass(frozen=True, kw_only=True)
class EncodingConfig:
    """How the device partitions and encodes a frame."""

    tile_size: int = setting(
        DEFAULT_TILE_PX, min=MIN_TILE_SIZE, max=MAX_TILE_SIZE, unit="px",
        help="tile side, a multiple of 16 (a multiple of 32 suits every codec here)",
    )  # fmt: skip
    margin_px: int = setting(
        8, min=0, help="object masks are dilated by this much before tiles are classed"
    )
    min_new_points: int = setting(
        2, min=1, help="new-content features a tile needs to count as new content"
    )
    high: int = setting(
        85, min=1, max=100, help="still-codec quality of dynamic-object and new-content tiles"
    )
    medium: int = setting(70, min=1, max=100, help="still-codec quality of static-object tiles")
    low: int = setting(30, min=1, max=100, help="still-codec quality of background tiles")
    low_scale: int = setting(2, choices=(1, 2), help="background coded at 1/low_scale resolution")
    thin_high: int = setting(
        70, min=1, max=100,
        help="still-codec quality of high tiles on a thin uplink: where even a frame at the "
        "model's size takes longer to go up than a model call (send_size auto, tiled codecs)",
    )  # fmt: skip
    thin_medium: int = setting(
        60, min=1, max=100, help="still-codec quality of static-object tiles on a thin uplink"
    )
    thin_low: int = setting(
        25, min=1, max=100, help="still-codec quality of background tiles on a thin uplink"
    )
    hevc_crf: int = setting(22, min=0, max=51, help="libx265 CRF of the high tiles (hevc-roi)")
    hevc_medium_dqp: int = setting(
        4, min=0, max=25, unit="QP steps", help="QP added for static-object tiles (hevc-roi)"
    )
    hevc_low_dqp: int = setting(
        12, min=0, max=25, unit="QP steps", help="QP added for background tiles (hevc-roi)"
    )
    hevc_preset: str = setting("ultrafast", help="libx265 preset")
    prior_epsilon_px: float = setting(
        2.0, min=0, help="Douglas-Peucker tolerance of the priors' rings sent with a frame"
    )

    def __post_init__(self) -> None:
        check_settings(self)
        if self.tile_size % 16:
            raise ValueError(f"tile_size must be a multiple of 16, got {self.tile_size}")

    def thin(self) -> EncodingConfig:
        """These settings with the thin-link qualities as the levels' qualities."""
        return dataclasses.replace(
            self, high=self.thin_high, medium=self.thin_medium, low=self.thin_low
        )

    def quality(self, level: int) -> int:
        """Still-codec quality (1..100) of a level."""
        return {HIGH: self.high, MEDIUM: self.medium, LOW: self.low}[level]

    def hevc_dqp(self, level: int) -> int:
        """QP offset of a level for ``hevc-roi`` (0 for high)."""
        return {HIGH: 0, MEDIUM: self.hevc_medium_dqp, LOW: self.hevc_low_dqp}[level]
