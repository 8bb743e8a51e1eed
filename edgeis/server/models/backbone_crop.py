"""Backbone restriction (beyond the paper, behind its own flag): when an image's prior regions
cover a small part of it, the backbone, the RPN and the RoI heads run on the padded crop around
them only, and the detections are moved back into the image.

``BackboneCropRCNN`` is torchvision's ``GeneralizedRCNN`` with the same call contract,
``model(images, priors)`` in eval mode; images without priors, or whose crop would be too large to
be worth it, run on the whole resized image as one batch, the crops as another (zero-padded to
the largest crop).
"""

from __future__ import annotations

import math
from collections import OrderedDict

from torch import Tensor, nn
from torchvision.models.detection.generalized_rcnn import GeneralizedRCNN
from torchvision.models.detection.image_list import ImageList

from edgeis.server.models.priors import Priors, check_priors, has_priors, padded_boxes

Crop = tuple[int, int, int, int]  # x0, y0, x1, y1, px of the resized image


class BackboneCropRCNN(GeneralizedRCNN):
    """GeneralizedRCNN that runs each image with priors on the crop around them.

    pad_fraction / pad_min_px: crop padding around the regions (px of the resized image).
    max_coverage: largest crop, as a share of the image, worth restricting to."""

    def __init__(
        self,
        backbone: nn.Module,
        rpn: nn.Module,
        roi_heads: nn.Module,
        transform: nn.Module,
        *,
        pad_fraction: float,
        pad_min_px: float,
        max_coverage: float,
    ) -> None:
        super().__init__(backbone, rpn, roi_heads, transform)
        self.pad_fraction = pad_fraction
        self.pad_min_px = pad_min_px
        self.max_coverage = max_coverage

    def forward(  # type: ignore[override]
        self, images: list[Tensor], targets: list[Priors] | None = None
    ) -> list[dict[str, Tensor]] | dict[str, Tensor]:
        """torchvision's contract; in eval mode ``targets`` are the images' priors."""
        if self.training or not has_priors(targets):
            return super().forward(images, targets)
        assert targets is not None
        check_priors(targets, len(images))
        original_sizes = [(int(im.shape[-2]), int(im.shape[-1])) for im in images]
        batch, priors = self.transform(images, targets)
        assert priors is not None
        crops = [self._crop(p, size) for p, size in zip(priors, batch.image_sizes, strict=True)]
        detections: list[dict[str, Tensor] | None] = [None] * len(images)
        full = [i for i, c in enumerate(crops) if c is None]
        cropped = [i for i, c in enumerate(crops) if c is not None]
        if full:
            sub = ImageList(batch.tensors[full], [batch.image_sizes[i] for i in full])
            for i, d in zip(full, self._detect(sub, [priors[i] for i in full]), strict=True):
                detections[i] = d
        if cropped:
            sub, shifted = self._crop_batch(
                batch, cropped, [crops[i] for i in cropped], [priors[i] for i in cropped]
            )
            for i, d in zip(cropped, self._detect(sub, shifted), strict=True):
                x0, y0 = crops[i][0], crops[i][1]
                d["boxes"] = d["boxes"] + d["boxes"].new_tensor([x0, y0, x0, y0])
                detections[i] = d
        return self.transform.postprocess(detections, batch.image_sizes, original_sizes)

    def _detect(self, batch: ImageList, priors: list[Priors]) -> list[dict[str, Tensor]]:
        """Backbone, RPN and RoI heads on one batch, as GeneralizedRCNN runs them."""
        features = self.backbone(batch.tensors)
        if isinstance(features, Tensor):
            features = OrderedDict([("0", features)])
        proposals, _ = self.rpn(batch, features, priors)
        detections, _ = self.roi_heads(features, proposals, batch.image_sizes, priors)
        return detections

    def _crop(self, priors: Priors, size: tuple[int, int]) -> Crop | None:
        """The crop of the resized image around the regions, aligned to the backbone's size
        divisor; None when there are no regions or the crop is too large to be worth it."""
        if len(priors["boxes"]) == 0:
            return None
        h, w = size
        boxes = padded_boxes(priors["boxes"], self.pad_fraction, self.pad_min_px)
        align = self.transform.size_divisible
        x0 = max(0, math.floor(float(boxes[:, 0].min()) / align) * align)
        y0 = max(0, math.floor(float(boxes[:, 1].min()) / align) * align)
        x1 = min(w, math.ceil(float(boxes[:, 2].max()) / align) * align)
        y1 = min(h, math.ceil(float(boxes[:, 3].max()) / align) * align)
        if x1 <= x0 or y1 <= y0 or (x1 - x0) * (y1 - y0) > self.max_coverage * h * w:
            return None
        return x0, y0, x1, y1

    def _crop_batch(
        self, batch: ImageList, indices: list[int], crops: list[Crop], priors: list[Priors]
    ) -> tuple[ImageList, list[Priors]]:
        """The crops of images ``indices`` of ``batch`` as one zero-padded batch, and their
        priors in crop coordinates."""
        align = self.transform.size_divisible
        height = max(math.ceil((c[3] - c[1]) / align) * align for c in crops)
        width = max(math.ceil((c[2] - c[0]) / align) * align for c in crops)
        tensors = batch.tensors.new_zeros((len(crops), batch.tensors.shape[1], height, width))
        for row, (i, (x0, y0, x1, y1)) in enumerate(zip(indices, crops, strict=True)):
            tensors[row, :, : y1 - y0, : x1 - x0] = batch.tensors[i, :, y0:y1, x0:x1]
        sizes = [(c[3] - c[1], c[2] - c[0]) for c in crops]
        shifted = []
        for p, (x0, y0, _, _) in zip(priors, crops, strict=True):
            offset = p["boxes"].new_tensor([x0, y0, x0, y0])
            shifted.append({**p, "boxes": p["boxes"] - offset})
        return ImageList(tensors, sizes), shifted
