"""Contour-instructed Mask R-CNN (paper IV): torchvision Mask R-CNN with the RPN replaced by
``PriorGuidedRPN`` (dynamic anchor placement) and the RoI heads by ``PriorGuidedRoIHeads`` (RoI
pruning), plus, beyond the paper and behind its own flag, backbone restriction: when an image's
regions cover a small part of it, the backbone runs on the padded crop around them only.

``forward(images, priors=[...])`` takes one ``ImagePriors`` (or None) per image, so one call
serves a batch of frames from different clients. Without priors, and in training, it is exactly
the stock Mask R-CNN forward. The state dict is the stock model's: any Mask R-CNN checkpoint loads.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import torch
from torch import Tensor
from torchvision.models.detection.generalized_rcnn import GeneralizedRCNN
from torchvision.models.detection.image_list import ImageList

from edgeis.server.models.anchor_placement import AnchorPlacementConfig, PriorGuidedRPN
from edgeis.server.models.priors import ImagePriors, padded_boxes
from edgeis.server.models.roi_pruning import PriorGuidedRoIHeads, RoIPruningConfig


@dataclass(frozen=True, kw_only=True)
class AccelerationConfig:
    """anchors: IV-A on. pruning: IV-B on. backbone: backbone restriction on (beyond the paper).
    backbone_pad_fraction / backbone_pad_min_px: crop padding around the regions (px of the resized
    image). backbone_max_coverage: largest crop, as a share of the image, worth restricting to."""

    anchors: bool = True
    pruning: bool = True
    backbone: bool = False
    placement: AnchorPlacementConfig = field(default_factory=AnchorPlacementConfig)
    roi_pruning: RoIPruningConfig = field(default_factory=RoIPruningConfig)
    backbone_pad_fraction: float = 0.25
    backbone_pad_min_px: float = 32.0
    backbone_max_coverage: float = 0.5


VANILLA = AccelerationConfig(anchors=False, pruning=False, backbone=False)


@dataclass
class StageTimes:
    """Accumulated wall time per stage, ms; RoIs that entered the box head; feature-map cells
    the RPN head evaluated, and all cells of the maps it ran on (those of the crop, for an image
    whose backbone was restricted; the stock RPN evaluates every cell)."""

    backbone_ms: float = 0.0
    rpn_ms: float = 0.0
    heads_ms: float = 0.0
    rois: int = 0
    rpn_cells: int = 0
    rpn_cells_total: int = 0


class _Clock:
    """Stage laps, ms. On CUDA each lap waits for the device (``synchronize``) so a stage is
    charged its own kernels; only when ``exact`` (someone reads the times), since the waits
    cost the served call its overlap."""

    def __init__(self, device: torch.device, *, exact: bool) -> None:
        self._cuda = device.type == "cuda" and exact
        self._start = self._now()

    def _now(self) -> float:
        if self._cuda:
            torch.cuda.synchronize()
        return time.perf_counter()

    def lap(self) -> float:
        """ms since the previous lap."""
        now = self._now()
        elapsed, self._start = (now - self._start) * 1000.0, now
        return elapsed


class AcceleratedMaskRCNN(GeneralizedRCNN):
    """GeneralizedRCNN(backbone, PriorGuidedRPN, PriorGuidedRoIHeads, transform) with priors."""

    def __init__(
        self,
        backbone: torch.nn.Module,
        rpn: PriorGuidedRPN,
        roi_heads: PriorGuidedRoIHeads,
        transform: torch.nn.Module,
        acceleration: AccelerationConfig,
    ) -> None:
        super().__init__(backbone, rpn, roi_heads, transform)
        self.acceleration = acceleration

    @classmethod
    def from_model(
        cls, model: GeneralizedRCNN, acceleration: AccelerationConfig
    ) -> AcceleratedMaskRCNN:
        """``model`` (torchvision Mask R-CNN) with RPN and RoI heads replaced; shares weights."""
        accelerated = cls(
            model.backbone,
            PriorGuidedRPN.from_rpn(model.rpn, acceleration.placement),
            PriorGuidedRoIHeads.from_roi_heads(model.roi_heads, acceleration.roi_pruning),
            model.transform,
            acceleration,
        )
        accelerated.train(model.training)
        return accelerated

    def forward(  # type: ignore[override]
        self,
        images: list[Tensor],
        targets: list[dict[str, Tensor]] | None = None,
        priors: Sequence[ImagePriors | None] | None = None,
        times: StageTimes | None = None,
        acceleration: AccelerationConfig | None = None,
    ):
        """Stock Mask R-CNN forward when training or when no image has priors (and no ``times``);
        otherwise accelerated inference. images: (3, H, W) float in [0, 1]; priors: one per image
        in that image's pixels. Returns torchvision's per-image dicts (boxes, labels, scores,
        masks (N, 1, H, W) probabilities)."""
        if self.training or (times is None and (priors is None or all(p is None for p in priors))):
            return super().forward(images, targets)
        return self.infer(
            images,
            priors or [None] * len(images),
            times or StageTimes(),
            acceleration,
            exact_times=times is not None,
        )

    @torch.no_grad()
    def infer(
        self,
        images: list[Tensor],
        priors: Sequence[ImagePriors | None],
        times: StageTimes,
        acceleration: AccelerationConfig | None = None,
        *,
        exact_times: bool = True,
    ) -> list[dict[str, Tensor]]:
        """Accelerated inference of one batch; stage times are added to ``times`` (on CUDA
        each stage waits for the device unless ``exact_times`` is off)."""
        config = acceleration or self.acceleration
        if len(priors) != len(images):
            raise ValueError(f"{len(images)} images but {len(priors)} prior sets")
        original_sizes = [(int(im.shape[-2]), int(im.shape[-1])) for im in images]
        batch, _ = self.transform(images)
        regions = [
            None
            if p is None
            else p.scaled(size[1] / orig[1], size[0] / orig[0], batch.tensors.device)
            for p, size, orig in zip(priors, batch.image_sizes, original_sizes, strict=True)
        ]
        crops = [
            self._crop(r, size, config) if config.backbone else None
            for r, size in zip(regions, batch.image_sizes, strict=True)
        ]
        detections: list[dict[str, Tensor] | None] = [None] * len(images)
        full = [i for i, c in enumerate(crops) if c is None]
        cropped = [i for i, c in enumerate(crops) if c is not None]
        if full:
            tensors = batch.tensors[full]
            sub = ImageList(tensors, [batch.image_sizes[i] for i in full])
            for i, d in zip(
                full,
                self._detect(sub, [regions[i] for i in full], times, config, exact_times),
                strict=True,
            ):
                detections[i] = d
        if cropped:
            sub, shifted = self._crop_batch(
                batch, cropped, [crops[i] for i in cropped], [regions[i] for i in cropped]
            )
            detected = self._detect(sub, shifted, times, config, exact_times)
            for i, d in zip(cropped, detected, strict=True):
                x0, y0 = crops[i][0], crops[i][1]
                d["boxes"] = d["boxes"] + d["boxes"].new_tensor([x0, y0, x0, y0])
                detections[i] = d
        return self.transform.postprocess(detections, batch.image_sizes, original_sizes)

    def _detect(
        self,
        batch: ImageList,
        regions: list[ImagePriors | None],
        times: StageTimes,
        config: AccelerationConfig,
        exact_times: bool,
    ) -> list[dict[str, Tensor]]:
        clock = _Clock(batch.tensors.device, exact=exact_times)
        features = self.backbone(batch.tensors)
        times.backbone_ms += clock.lap()
        map_cells = sum(int(m.shape[-2]) * int(m.shape[-1]) for m in features.values())
        times.rpn_cells_total += map_cells * len(batch.image_sizes)
        if config.anchors or config.pruning:
            used = regions if config.anchors else [None] * len(regions)
            proposals = self.rpn.propose(batch, features, used, config.placement)
            boxes, scores = proposals.boxes, proposals.scores
            times.rpn_cells += sum(proposals.cells)
        else:
            boxes, _ = self.rpn(batch, features)
            scores = None
            times.rpn_cells += map_cells * len(batch.image_sizes)
        times.rpn_ms += clock.lap()
        if config.pruning and scores is not None:
            boxes = self.roi_heads.prune(boxes, scores, regions, config.roi_pruning)
        times.rois += sum(len(b) for b in boxes)
        detections, _ = self.roi_heads(features, boxes, batch.image_sizes)
        times.heads_ms += clock.lap()
        return detections

    def _crop(
        self, regions: ImagePriors | None, size: tuple[int, int], config: AccelerationConfig
    ) -> tuple[int, int, int, int] | None:
        """(x0, y0, x1, y1) crop of the resized image around the regions, aligned to the backbone's
        size divisor; None when there are no regions or the crop is too large to be worth it."""
        if regions is None or len(regions) == 0:
            return None
        h, w = size
        boxes = padded_boxes(
            regions.boxes, config.backbone_pad_fraction, config.backbone_pad_min_px
        )
        align = self.transform.size_divisible
        x0 = max(0, math.floor(float(boxes[:, 0].min()) / align) * align)
        y0 = max(0, math.floor(float(boxes[:, 1].min()) / align) * align)
        x1 = min(w, math.ceil(float(boxes[:, 2].max()) / align) * align)
        y1 = min(h, math.ceil(float(boxes[:, 3].max()) / align) * align)
        if x1 <= x0 or y1 <= y0 or (x1 - x0) * (y1 - y0) > config.backbone_max_coverage * h * w:
            return None
        return x0, y0, x1, y1

    def _crop_batch(
        self,
        batch: ImageList,
        indices: list[int],
        crops: list[tuple[int, int, int, int]],
        regions: list[ImagePriors | None],
    ) -> tuple[ImageList, list[ImagePriors | None]]:
        """The crops of images ``indices`` of ``batch`` as one zero-padded batch, and their regions
        in crop coordinates."""
        align = self.transform.size_divisible
        height = max(math.ceil((c[3] - c[1]) / align) * align for c in crops)
        width = max(math.ceil((c[2] - c[0]) / align) * align for c in crops)
        tensors = batch.tensors.new_zeros((len(crops), batch.tensors.shape[1], height, width))
        for row, (i, (x0, y0, x1, y1)) in enumerate(zip(indices, crops, strict=True)):
            tensors[row, :, : y1 - y0, : x1 - x0] = batch.tensors[i, :, y0:y1, x0:x1]
        sizes = [(c[3] - c[1], c[2] - c[0]) for c in crops]
        shifted = [
            None if r is None else r.shifted(c[0], c[1])
            for r, c in zip(regions, crops, strict=True)
        ]
        return ImageList(tensors, sizes), shifted
