"""Dynamic anchor placement (paper IV-A): an RPN that runs its head and places anchors only in
feature windows around the prior and new-content regions.

``PriorGuidedRPN`` is torchvision's ``RegionProposalNetwork`` called as torchvision calls it,
``rpn(images, features, targets)``; in eval mode ``targets`` are the images' priors
(``edgeis.server.models.priors``, resized with the images). Per image, each region (padded a
little: the prior box is the device's estimate, and a proposal comes from an anchor centred in its
object) is mapped onto every FPN level; the union of the regions' cells is tiled by disjoint
windows; the head's 3x3 conv runs unpadded on each window cut with a one-cell halo (so window cells
get the values the full map would give), the 1x1 predictors run once on all window cells, anchors
are generated for those cells only, and the stock selection (per-level top-n, NMS, top-n) picks
proposals (with ``scale_budget``, its top-n budgets scaled by the share of cells evaluated). A
level whose windows cover most of it is evaluated whole; an image with no regions, or whose
windows cover more than ``fallback_coverage`` of all cells, is evaluated as the stock RPN
evaluates it (dense convs on the whole maps) with the stock budgets. In training, or when no
image has a prior box, it is the stock RPN. Proposals come out as the stock RPN gives them: each
image's best first (highest objectness), which RoI pruning relies on.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn
from torch.nn import functional as F
from torchvision.models.detection.image_list import ImageList
from torchvision.models.detection.rpn import RegionProposalNetwork, concat_box_prediction_layers
from torchvision.ops import boxes as box_ops

from edgeis.server.models.priors import Priors, check_priors, has_priors, padded_boxes
from edgeis.server.models.settings import AnchorPlacementConfig
from edgeis.server.models.windows import (
    Window,
    box_rectangles,
    disjoint_windows,
    union_area,
    window_area,
)


def _halo(head: nn.Module) -> int:
    """Cells of context the head's conv tower needs around a window (one per 3x3 conv)."""
    return sum(
        (m.kernel_size[0] // 2) * m.dilation[0]
        for m in head.conv.modules()
        if isinstance(m, nn.Conv2d)
    )


class PriorGuidedRPN(RegionProposalNetwork):
    """RegionProposalNetwork that evaluates only the windows of each image's regions."""

    def __init__(self, *args, placement: AnchorPlacementConfig | None = None, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.placement = placement or AnchorPlacementConfig()

    @classmethod
    def from_rpn(
        cls, rpn: RegionProposalNetwork, placement: AnchorPlacementConfig
    ) -> PriorGuidedRPN:
        """A PriorGuidedRPN sharing ``rpn``'s head, anchor generator and settings."""
        guided = cls(
            rpn.anchor_generator,
            rpn.head,
            rpn.proposal_matcher.high_threshold,
            rpn.proposal_matcher.low_threshold,
            rpn.fg_bg_sampler.batch_size_per_image,
            rpn.fg_bg_sampler.positive_fraction,
            dict(rpn._pre_nms_top_n),
            dict(rpn._post_nms_top_n),
            rpn.nms_thresh,
            rpn.score_thresh,
            placement=placement,
        )
        guided.train(rpn.training)
        return guided

    def windows_for(
        self,
        regions: Tensor,
        image_size: tuple[int, int],
        grids: list[tuple[int, int]],
        strides: list[tuple[int, int]],
    ) -> list[list[Window]] | None:
        """Per level, the windows to evaluate for one image's region boxes (R, 4) (resized-image
        px); None = the whole maps, as the stock RPN evaluates them."""
        if len(regions) == 0:
            return None
        cfg = self.placement
        boxes = padded_boxes(regions, cfg.pad_fraction, cfg.pad_min_px)
        h, w = image_size
        boxes = torch.stack(
            [
                boxes[:, 0].clamp(0, w),
                boxes[:, 1].clamp(0, h),
                boxes[:, 2].clamp(0, w),
                boxes[:, 3].clamp(0, h),
            ],
            1,
        )
        in_view = (boxes[:, 2] > boxes[:, 0]) & (boxes[:, 3] > boxes[:, 1])
        if not bool(in_view.any()):
            return None  # every region past the image's edge (objects that left the view)
        boxes = boxes[in_view]
        # The cells each level would evaluate are counted first (a raster), so that an image
        # over the fallback coverage, the common case once the border strips are regions, skips
        # the windows' construction.
        rectangles = [
            box_rectangles(boxes, stride, grid, cfg.pad_cells)
            for grid, stride in zip(grids, strides, strict=True)
        ]
        areas = [union_area(level, grid) for level, grid in zip(rectangles, grids, strict=True)]
        whole = [
            area > cfg.level_fallback * grid[0] * grid[1]
            for area, grid in zip(areas, grids, strict=True)
        ]
        evaluated = sum(
            grid[0] * grid[1] if all_of_it else area
            for area, grid, all_of_it in zip(areas, grids, whole, strict=True)
        )
        total = sum(g[0] * g[1] for g in grids)
        if evaluated > cfg.fallback_coverage * total:
            return None
        return [
            [(0, grid[0], 0, grid[1])] if all_of_it else disjoint_windows(level)
            for level, grid, all_of_it in zip(rectangles, grids, whole, strict=True)
        ]

    def image_windows(
        self, images: ImageList, features: dict[str, Tensor], priors: list[Priors]
    ) -> list[list[list[Window]] | None]:
        """``windows_for`` of every image of a batch (its priors resized with it)."""
        grids, strides = _grids_and_strides(images, features)
        return [
            self.windows_for(p["boxes"], size, grids, strides)
            for p, size in zip(priors, images.image_sizes, strict=True)
        ]

    def evaluated_cells(
        self,
        images: ImageList,
        features: dict[str, Tensor],
        targets: list[Priors] | None = None,
    ) -> list[int]:
        """Per image, the feature-map cells ``forward`` evaluates the head on for these
        arguments (all cells of the maps when it runs as the stock RPN)."""
        grids, _ = _grids_and_strides(images, features)
        total = sum(g[0] * g[1] for g in grids)
        if self.training or not has_priors(targets):
            return [total] * len(images.image_sizes)
        return [
            total if w is None else sum(window_area(level) for level in w)
            for w in self.image_windows(images, features, targets)
        ]

    def _tower(self, feature: Tensor, window: Window, halo: int) -> Tensor:
        """The head's conv tower on one window of a (C, H, W) map -> (C, h * w), cells row-major.
        The window is cut with ``halo`` cells of context (zeros past the map's edge, as the
        stock padded conv sees them) and the stock one-conv tower runs unpadded on it, so only
        window cells are computed; deeper towers run padded on the cut and are cropped."""
        y0, y1, x0, x1 = window
        h, w = feature.shape[-2:]
        cy0, cx0 = max(0, y0 - halo), max(0, x0 - halo)
        cy1, cx1 = min(h, y1 + halo), min(w, x1 + halo)
        crop = feature[None, :, cy0:cy1, cx0:cx1]
        edges = (cx0 - (x0 - halo), (x1 + halo) - cx1, cy0 - (y0 - halo), (y1 + halo) - cy1)
        if any(edges):
            crop = F.pad(crop, edges)
        convs = [m for m in self.head.conv.modules() if isinstance(m, nn.Conv2d)]
        if len(convs) == 1:
            conv = convs[0]
            t = torch.relu(F.conv2d(crop, conv.weight, conv.bias, dilation=conv.dilation))
        else:
            t = self.head.conv(crop)[:, :, halo : halo + y1 - y0, halo : halo + x1 - x0]
        return t[0].flatten(1)

    def _cell_anchors(
        self, windows: list[Window], level: int, stride: tuple[int, int], like: Tensor
    ) -> Tensor:
        """(n * A, 4) anchors of the windows' cells in the stock order (cell, then anchor)."""
        base = self.anchor_generator.cell_anchors[level].to(like)
        cells = [torch.zeros((0, 4), dtype=torch.int32, device=like.device)]
        for y0, y1, x0, x1 in windows:
            ys = torch.arange(y0, y1, device=like.device, dtype=torch.int32) * stride[0]
            xs = torch.arange(x0, x1, device=like.device, dtype=torch.int32) * stride[1]
            sy, sx = torch.meshgrid(ys, xs, indexing="ij")
            cells.append(torch.stack([sx.reshape(-1), sy.reshape(-1)] * 2, dim=1))
        return (torch.cat(cells)[:, None, :] + base[None, :, :]).reshape(-1, 4)

    def _image_outputs(
        self, maps: list[Tensor], windows: list[list[Window]], strides: list[tuple[int, int]]
    ) -> tuple[Tensor, Tensor, Tensor, list[int]]:
        """objectness logits (P,), deltas (P, 4), anchors (P, 4) and per-level counts of one
        image's windows; ``maps`` are that image's (C, H, W) levels. The 1x1 predictors run once
        on all of the image's window cells."""
        halo = _halo(self.head)
        towers, anchors, counts = [], [], []
        for level, level_windows in enumerate(windows):
            cells = [self._tower(maps[level], window, halo) for window in level_windows]
            towers += cells
            anchors.append(self._cell_anchors(level_windows, level, strides[level], maps[level]))
            counts.append(sum(c.shape[1] for c in cells))
        t = torch.cat(towers, dim=1)  # (C, n)
        cls, box = self.head.cls_logits, self.head.bbox_pred
        a = cls.out_channels
        logits = torch.addmm(cls.bias[:, None], cls.weight.flatten(1), t)  # (A, n)
        deltas = torch.addmm(box.bias[:, None], box.weight.flatten(1), t)  # (4A, n)
        logits = logits.t().reshape(-1)
        deltas = deltas.view(a, 4, -1).permute(2, 0, 1).reshape(-1, 4)
        return logits, deltas, torch.cat(anchors), [c * a for c in counts]

    def _whole_map_outputs(
        self, images: ImageList, maps: list[Tensor], i: int
    ) -> tuple[Tensor, Tensor, Tensor, list[int]]:
        """``_image_outputs`` of image ``i`` over its whole maps, computed as the stock RPN
        computes them (the head's dense convs, the anchor generator's grid): same values, same
        order (level, cell row-major, anchor), and a fallback costs what the stock RPN costs."""
        levels = [m[i : i + 1] for m in maps]
        objectness, deltas = self.head(levels)
        counts = [int(o[0].numel()) for o in objectness]
        logits, deltas = concat_box_prediction_layers(objectness, deltas)
        one = ImageList(images.tensors[i : i + 1], [images.image_sizes[i]])
        anchors = self.anchor_generator(one, levels)[0]
        return logits.reshape(-1), deltas, anchors, counts

    def _select(
        self,
        boxes: Tensor,
        logits: Tensor,
        counts: list[int],
        image_size: tuple[int, int],
        share: float,
    ) -> Tensor:
        """The stock ``filter_proposals`` for one image (per-level top-n, clip, small and low
        boxes out, per-level NMS, top-n), with both top-n budgets times ``share`` (the share of
        anchors placed; 1.0 gives exactly the stock selection). boxes (P, 4), logits (P,); returns
        the kept boxes, best first."""
        pre_n = max(1, round(self.pre_nms_top_n() * share))
        post_n = max(1, round(self.post_nms_top_n() * share))
        chosen, levels, offset = [], [], 0
        for level, n in enumerate(counts):
            top = logits[offset : offset + n].topk(min(pre_n, n)).indices + offset
            chosen.append(top)
            levels.append(torch.full_like(top, level))
            offset += n
        index = torch.cat(chosen)
        level_of = torch.cat(levels)
        boxes = box_ops.clip_boxes_to_image(boxes[index], image_size)
        scores = torch.sigmoid(logits[index])
        keep = box_ops.remove_small_boxes(boxes, self.min_size)
        boxes, scores, level_of = boxes[keep], scores[keep], level_of[keep]
        keep = torch.where(scores >= self.score_thresh)[0]
        boxes, scores, level_of = boxes[keep], scores[keep], level_of[keep]
        keep = box_ops.batched_nms(boxes, scores, level_of, self.nms_thresh)[:post_n]
        return boxes[keep]

    def forward(  # type: ignore[override]
        self,
        images: ImageList,
        features: dict[str, Tensor],
        targets: list[Priors] | None = None,
    ) -> tuple[list[Tensor], dict[str, Tensor]]:
        """torchvision's contract: (per image, proposals (P, 4) resized-image px best first;
        losses). In eval mode with priors, only their windows are evaluated (no losses)."""
        if self.training or not has_priors(targets):
            return super().forward(images, features, targets)
        assert targets is not None
        check_priors(targets, len(images.image_sizes))
        maps = list(features.values())
        grids, strides = _grids_and_strides(images, features)
        total_cells = sum(g[0] * g[1] for g in grids)
        proposals = []
        for i, (image_size, windows) in enumerate(
            zip(images.image_sizes, self.image_windows(images, features, targets), strict=True)
        ):
            if windows is None:
                logits, deltas, anchors, counts = self._whole_map_outputs(images, maps, i)
                evaluated = total_cells
            else:
                logits, deltas, anchors, counts = self._image_outputs(
                    [m[i] for m in maps], windows, strides
                )
                evaluated = sum(window_area(w) for w in windows)
            share = evaluated / total_cells if self.placement.scale_budget else 1.0
            boxes = self.box_coder.decode_single(deltas, anchors)
            proposals.append(self._select(boxes, logits, counts, image_size, share))
        return proposals, {}


def _grids_and_strides(
    images: ImageList, features: dict[str, Tensor]
) -> tuple[list[tuple[int, int]], list[tuple[int, int]]]:
    """Per level, (H, W) cells of the maps and (sy, sx) px of the batch per cell."""
    grids = [(int(m.shape[-2]), int(m.shape[-1])) for m in features.values()]
    size = images.tensors.shape[-2:]
    return grids, [(int(size[0] // g[0]), int(size[1] // g[1])) for g in grids]
