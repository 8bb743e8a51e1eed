"""How a Mask R-CNN is served and accelerated, as data that imports no torch: the ``[segmenter]``
table's model keys (``MaskRCNNConfig``) and its ``[segmenter.acceleration]`` table with
``placement`` (IV-A, ``anchor_placement``) and ``roi_pruning`` (IV-B, ``roi_pruning``)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from edgeis.configspec import check_settings, setting
from edgeis.server.models.resize import MIN_RESIZE_PX


@dataclass(frozen=True, kw_only=True)
class AnchorPlacementConfig:
    """Dynamic anchor placement (paper IV-A): where the RPN runs around each region."""

    pad_fraction: float = setting(
        0.05, min=0, help="region padding, share of the resized image's longer side"
    )
    pad_min_px: float = setting(4.0, min=0, help="region padding at least, resized-image px")
    pad_cells: int = setting(0, min=0, help="extra feature-map cells on each side, every level")
    level_fallback: float = setting(
        0.9, min=0, max=1,
        help="share of a level's map above which that whole level is evaluated (one dense conv "
        "is cheaper than many windows)",
    )  # fmt: skip
    fallback_coverage: float = setting(
        0.6, min=0, max=1,
        help="share of all cells above which the image uses the stock RPN (beyond about 0.6 the "
        "windows' convs cost as much as the dense ones; edgeis bench edge)",
    )  # fmt: skip
    scale_budget: bool = setting(
        False, help="scale the pre- and post-NMS top-n budgets by the share of cells evaluated"
    )

    def __post_init__(self) -> None:
        check_settings(self)


@dataclass(frozen=True, kw_only=True)
class RoIPruningConfig:
    """RoI pruning (paper IV-B): which proposals reach the box and mask heads."""

    pad_fraction: float = setting(
        0.05, min=0, help="region padding for grouping, share of the longer side (as placement)"
    )
    pad_min_px: float = setting(4.0, min=0, help="region padding at least, resized-image px")
    known_min_iou: float = setting(
        0.1,
        min=0,
        max=1,
        help="a known object's proposals overlapping its prior box less are pruned",
    )
    known_top_k: int = setting(
        64, min=1, help="most survivors per known object (highest IoU with the prior box first)"
    )
    fast_nms_iou: float = setting(
        0.7, min=0, max=1, help="Fast NMS threshold for the proposals of unknown regions"
    )
    unknown_top_k: int = setting(48, min=1, help="most survivors from unknown regions per image")

    def __post_init__(self) -> None:
        check_settings(self)


@dataclass(frozen=True, kw_only=True)
class AccelerationConfig:
    """Which parts of the contour-instructed model run (paper IV), and backbone restriction
    (beyond the paper: the backbone runs on the padded crop around the regions only)."""

    anchors: bool = setting(True, help="dynamic anchor placement (IV-A)")
    pruning: bool = setting(True, help="RoI pruning (IV-B)")
    backbone: bool = setting(False, help="backbone restriction (beyond the paper)")
    border_share: float = setting(
        0.1, min=0, max=0.5,
        help="every request with regions also searches the strips this share of the frame deep "
        "along its edges, where objects come into view before the device can mark them (0: off)",
    )  # fmt: skip
    placement: AnchorPlacementConfig = setting(
        factory=AnchorPlacementConfig, flag="placement-", help="anchor placement (IV-A)"
    )
    roi_pruning: RoIPruningConfig = setting(
        factory=RoIPruningConfig, flag="pruning-", help="RoI pruning (IV-B)"
    )
    backbone_pad_fraction: float = setting(
        0.25, min=0, help="backbone crop padding around the regions, share of the longer side"
    )
    backbone_pad_min_px: float = setting(
        32.0, min=0, help="backbone crop padding at least, resized-image px"
    )
    backbone_max_coverage: float = setting(
        0.5, min=0, max=1, help="largest crop, as a share of the image, worth restricting to"
    )

    def __post_init__(self) -> None:
        check_settings(self)


VANILLA = AccelerationConfig(anchors=False, pruning=False, backbone=False)


@dataclass(frozen=True, kw_only=True)
class MaskRCNNConfig:
    """How a Mask R-CNN checkpoint is served."""

    weights: Path | None = setting(
        None, default_words="the bundled model", metavar="PATH", help="Mask R-CNN checkpoint file"
    )
    arch: str | None = setting(
        None, default_words="the checkpoint's",
        help="Mask R-CNN architecture (a bare torchvision state dict is resnet50-fpn)",
    )  # fmt: skip
    device: str = setting("cpu", help="torch device, e.g. cpu or cuda")
    half: bool = setting(False, help="fp16 weights and activations on CUDA")
    backbone_bf16: bool = setting(
        False,
        help="the backbone in bfloat16, the rest in full precision (for hardware with bfloat16 "
        "arithmetic: CPUs with AMX or AVX512-BF16, recent GPUs; exclusive with half)",
    )
    score_threshold: float = setting(0.5, min=0, max=1, help="detections below it are dropped")
    mask_threshold: float = setting(0.5, min=0, max=1, help="mask probability -> mask pixel")
    min_size: int | None = setting(
        None, min=MIN_RESIZE_PX, unit="px", default_words="the checkpoint's",
        help="the model's internal resize of a frame's short side",
    )  # fmt: skip
    max_size: int | None = setting(
        None, min=MIN_RESIZE_PX, unit="px", default_words="the checkpoint's",
        help="the model's internal resize of a frame's long side",
    )  # fmt: skip
    accelerate: bool = setting(
        False, help="use the devices' priors: anchor placement and RoI pruning (paper IV)"
    )
    acceleration: AccelerationConfig = setting(
        factory=AccelerationConfig, flag="accel-",
        help="the accelerated model's parts and knobs (with accelerate)",
    )  # fmt: skip

    def __post_init__(self) -> None:
        check_settings(self)
        if self.half and self.backbone_bf16:
            raise ValueError("half and backbone_bf16 exclude each other: choose one precision")
        low, high = self.min_size, self.max_size
        if low is not None and high is not None and high < low:
            raise ValueError(f"max_size {self.max_size} is below min_size {self.min_size}")
