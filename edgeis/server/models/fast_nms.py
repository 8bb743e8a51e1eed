"""Fast NMS (YOLACT, Bolya et al. 2019; paper IV-B selects the RoIs of new content with it).

Greedy NMS visits boxes one at a time and lets only the survivors suppress; Fast NMS computes one
IoU matrix of the boxes in score order, keeps its upper triangle (each box against the boxes
scoring higher) and drops a box when any higher-scored box overlaps it more than the threshold,
whether that box survived or not. One matrix operation instead of a loop, at the price of
dropping a few boxes greedy NMS would keep.
"""

from __future__ import annotations

from torch import Tensor
from torchvision.ops import box_iou


def fast_nms_ranked(boxes: Tensor, iou_threshold: float) -> Tensor:
    """Indices, ascending, of the boxes (N, 4) x0 y0 x1 y1 that survive Fast NMS when they are
    given best first (row 0 scores highest)."""
    if len(boxes) == 0:
        return boxes.new_zeros(0).long()
    overlap = box_iou(boxes, boxes).triu_(diagonal=1)
    return (overlap.max(dim=0).values <= iou_threshold).nonzero().flatten()


def fast_nms(boxes: Tensor, scores: Tensor, iou_threshold: float) -> Tensor:
    """Indices, by descending score, of the boxes (N, 4) with scores (N,) that survive Fast NMS."""
    order = scores.argsort(descending=True)
    return order[fast_nms_ranked(boxes[order], iou_threshold)]
