"""RoI pruning (paper IV-B): RoIHeads that keep only the proposals worth a box and a mask.

``PriorGuidedRoIHeads`` is torchvision's ``RoIHeads`` called as torchvision calls it,
``roi_heads(features, proposals, image_shapes, targets)``; in eval mode ``targets`` are the images'
priors (``edgeis.server.models.priors``, resized with the images), and each image's proposals are
pruned by them before the stock box and mask heads run on the survivors.

Proposals are grouped by the region their centre falls in (padded like the anchor windows; the
region with the highest IoU wins when several contain it). In the region of a known object, the
proposals that overlap the prior box by at least ``known_min_iou`` survive, those overlapping it
most first, at most ``known_top_k``; the region's other proposals join the unknown ones below (a
small object in front of a larger known one, or inside its box, has a centre in the larger one's
region and barely overlaps its box: pruning those proposals lost such objects). (The paper's rule,
keep the Pareto front of score on the object's class c and IoU with the prior box, needs the box
classifier's score on c; the RPN is class-agnostic and ranking by its objectness drops the proposal
that vanilla's box head would have picked: on the bundled model's scenes that rule kept 0.79 mean
mask IoU against vanilla.) Proposals of new-content regions, or of no region, go through Fast NMS
(``fast_nms``), then the ``unknown_top_k`` best. The proposals' objectness is their order:
torchvision's RPN, and ``PriorGuidedRPN``, give each image's proposals best first.
"""

from __future__ import annotations

import torch
from torch import Tensor
from torchvision.models.detection.roi_heads import RoIHeads
from torchvision.ops import box_iou

from edgeis.server.models.fast_nms import fast_nms_ranked
from edgeis.server.models.priors import (
    UNKNOWN_CLASS,
    Priors,
    check_priors,
    has_priors,
    padded_boxes,
)
from edgeis.server.models.settings import RoIPruningConfig


def group_by_region(
    boxes: Tensor, regions: Tensor, config: RoIPruningConfig
) -> tuple[Tensor, Tensor]:
    """(P,) int64: the region (of ``regions`` (R, 4)) of each proposal (P, 4), -1 when its centre
    is in none; and (P,) the proposal's IoU with its region's box (-1 without a region)."""
    if len(regions) == 0 or len(boxes) == 0:
        none = torch.full((len(boxes),), -1, dtype=torch.int64, device=boxes.device)
        return none, torch.full((len(boxes),), -1.0, dtype=boxes.dtype, device=boxes.device)
    areas = padded_boxes(regions, config.pad_fraction, config.pad_min_px)
    cx = (boxes[:, 0] + boxes[:, 2]) / 2
    cy = (boxes[:, 1] + boxes[:, 3]) / 2
    inside = (
        (cx[:, None] >= areas[None, :, 0])
        & (cx[:, None] <= areas[None, :, 2])
        & (cy[:, None] >= areas[None, :, 1])
        & (cy[:, None] <= areas[None, :, 3])
    )
    iou = torch.where(
        inside, box_iou(boxes, regions), torch.full_like(inside, -1.0, dtype=boxes.dtype)
    )
    best_iou, best = iou.max(dim=1)
    return torch.where(best_iou >= 0, best, torch.full_like(best, -1)), best_iou


def prune_proposals(boxes: Tensor, priors: Priors, config: RoIPruningConfig) -> Tensor:
    """Indices, ascending, of the proposals (P, 4), given best first, that survive pruning by
    one image's ``priors`` (module docstring). One pass over all regions at once: a proposal in
    a known object's region that overlaps its box by ``known_min_iou`` ranks within that region
    by the overlap (the best ``known_top_k`` survive; equal overlaps by objectness); every other
    proposal is unknown."""
    regions, labels = priors["boxes"], priors["labels"]
    group, own_iou = group_by_region(boxes, regions, config)
    in_region = group >= 0
    known = torch.zeros_like(in_region)
    if len(regions):
        known[in_region] = labels[group[in_region]] != UNKNOWN_CLASS
    near = known & (own_iou >= config.known_min_iou)
    kept = []
    close = torch.nonzero(near).flatten()
    if len(close):
        # Sort by region, then by overlap, best first; a stable sort keeps objectness order.
        order = torch.argsort(own_iou[close], descending=True, stable=True)
        order = order[torch.argsort(group[close][order], stable=True)]
        ranked, regions_of = close[order], group[close][order]
        first = torch.searchsorted(regions_of, regions_of, right=False)
        rank = torch.arange(len(ranked), device=boxes.device) - first
        kept.append(ranked[rank < config.known_top_k])
    members = torch.nonzero(~near).flatten()
    if len(members):
        survivors = fast_nms_ranked(boxes[members], config.fast_nms_iou)
        kept.append(members[survivors[: config.unknown_top_k]])
    if not kept:
        return torch.zeros(0, dtype=torch.int64, device=boxes.device)
    return torch.cat(kept).sort().values


class PriorGuidedRoIHeads(RoIHeads):
    """torchvision RoIHeads whose inference first prunes each image's proposals by its priors."""

    def __init__(self, *args, pruning: RoIPruningConfig | None = None, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.pruning = pruning or RoIPruningConfig()

    @classmethod
    def from_roi_heads(cls, heads: RoIHeads, pruning: RoIPruningConfig) -> PriorGuidedRoIHeads:
        """A PriorGuidedRoIHeads sharing ``heads``' modules and settings."""
        guided = cls(
            heads.box_roi_pool,
            heads.box_head,
            heads.box_predictor,
            heads.proposal_matcher.high_threshold,
            heads.proposal_matcher.low_threshold,
            heads.fg_bg_sampler.batch_size_per_image,
            heads.fg_bg_sampler.positive_fraction,
            heads.box_coder.weights,
            heads.score_thresh,
            heads.nms_thresh,
            heads.detections_per_img,
            mask_roi_pool=heads.mask_roi_pool,
            mask_head=heads.mask_head,
            mask_predictor=heads.mask_predictor,
            pruning=pruning,
        )
        guided.train(heads.training)
        return guided

    def forward(  # type: ignore[override]
        self,
        features: dict[str, Tensor],
        proposals: list[Tensor],
        image_shapes: list[tuple[int, int]],
        targets: list[Priors] | None = None,
    ) -> tuple[list[dict[str, Tensor]], dict[str, Tensor]]:
        """torchvision's contract: (per image, detections; losses). In eval mode with priors,
        the box and mask heads see only each image's surviving proposals (all of an image's
        own when it has no prior box)."""
        if self.training or not has_priors(targets):
            return super().forward(features, proposals, image_shapes, targets)
        assert targets is not None
        check_priors(targets, len(proposals))
        pruned = [
            boxes
            if len(priors["boxes"]) == 0
            else boxes[prune_proposals(boxes, priors, self.pruning)]
            for boxes, priors in zip(proposals, targets, strict=True)
        ]
        return super().forward(features, pruned, image_shapes)
