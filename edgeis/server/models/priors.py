"""What the device tells the model about a frame, in the form torchvision takes targets.

A frame's priors are one dict, ``{"boxes": (R, 4) float32 x0 y0 x1 y1 frame pixels, "labels":
(R,) int64}``: known objects (label > 0, the class of the device's transferred mask) and
new-content boxes (label ``UNKNOWN_CLASS``, torchvision's background label: content the device
has not seen labelled). A batch passes one dict per image alongside the images, as torchvision
passes targets (``model(images, priors)`` in eval mode), so the model's transform scales them to
its resized input with the images. An image with no boxes is searched whole, as by the stock
model.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor

from edgeis.protocol import Box

UNKNOWN_CLASS = 0
# torchvision refuses target boxes without area; a prior narrower than this marks no region.
MIN_PRIOR_PX = 1.0

Priors = dict[str, Tensor]


def prior_targets(
    known: Sequence[tuple[int, Box]],
    new_content: Sequence[Box] = (),
    device: torch.device | None = None,
) -> Priors:
    """One image's priors from (class id, box) pairs of known objects and boxes of new content
    (frame pixels), on ``device`` (the images'); boxes under ``MIN_PRIOR_PX`` on a side are
    left out."""
    pairs = [(int(c), box) for c, box in known] + [(UNKNOWN_CLASS, box) for box in new_content]
    kept = [
        (c, box)
        for c, box in pairs
        if box[2] - box[0] >= MIN_PRIOR_PX and box[3] - box[1] >= MIN_PRIOR_PX
    ]
    boxes = torch.tensor([list(box) for _, box in kept], dtype=torch.float32).reshape(-1, 4)
    labels = torch.tensor([c for c, _ in kept], dtype=torch.int64)
    return {"boxes": boxes.to(device), "labels": labels.to(device)}


def border_boxes(width: int, height: int, share: float) -> list[Box]:
    """The four strips along a ``width`` x ``height`` frame's edges, ``share`` of its width
    (left, right) and of its height (top, bottom) deep, as new-content boxes: an object comes
    into view through them before any device could have marked it (none when ``share`` is 0)."""
    if share <= 0:
        return []
    dx, dy = share * width, share * height
    w, h = float(width), float(height)
    return [(0.0, 0.0, dx, h), (w - dx, 0.0, w, h), (0.0, 0.0, w, dy), (0.0, h - dy, w, h)]


def has_priors(priors: Sequence[Priors] | None) -> bool:
    """Whether any image of a batch has a prior box (otherwise the stock model runs)."""
    return priors is not None and any(len(p["boxes"]) for p in priors)


def check_priors(priors: Sequence[Priors], images: int) -> None:
    """ValueError unless ``priors`` is one well-formed dict per image of a batch of ``images``."""
    if len(priors) != images:
        raise ValueError(f"{images} images but {len(priors)} prior sets")
    for index, p in enumerate(priors):
        boxes, labels = p.get("boxes"), p.get("labels")
        if boxes is None or labels is None:
            raise ValueError(f"priors of image {index} need 'boxes' and 'labels', got {sorted(p)}")
        if boxes.ndim != 2 or boxes.shape[1] != 4:
            raise ValueError(
                f"prior boxes of image {index} must be (R, 4), got {tuple(boxes.shape)}"
            )
        if labels.shape != (boxes.shape[0],):
            raise ValueError(
                f"prior labels of image {index} must be ({boxes.shape[0]},),"
                f" got {tuple(labels.shape)}"
            )


def padded_boxes(boxes: Tensor, fraction: float, minimum: float) -> Tensor:
    """(R, 4) boxes grown on every side by max(``minimum``, ``fraction`` x the longer side), px."""
    size = torch.maximum(boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1])
    pad = torch.clamp(size * fraction, min=minimum)[:, None]
    return boxes + torch.cat([-pad, -pad, pad, pad], dim=1)
