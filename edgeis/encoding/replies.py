"""What masks cost on the wire: replies (contours and class labels, paper V) and request priors.

A reply instance and a prior are built from a mask exactly as the server builds an instance
(``edgeis.masks.mask_to_wire`` at the server's ``contour_epsilon_px``); a reply's size is that of
the encoded reply envelope. ``ring_iou`` is the IoU of the rasterised rings with the mask: what
the simplification costs in accuracy.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from edgeis.masks import mask_to_wire, rings_to_mask
from edgeis.protocol import (
    InferReply,
    Instance,
    Prior,
    ServerTimings,
    StatusCode,
    encode_message,
    encode_reply,
)
from edgeis.scoring import iou

_TIMINGS = ServerTimings(queued_ms=0.0, decode_ms=0.0, model_ms=0.0, encode_ms=0.0, batch_size=1)


def reply_for(masks: Sequence[tuple[int, np.ndarray]], epsilon_px: float) -> InferReply:
    """An InferReply for (class_id, (H, W) bool mask) pairs, score 1.0."""
    instances = []
    for class_id, mask in masks:
        wire = mask_to_wire(mask, epsilon_px)
        if wire is not None:
            box, rings = wire
            instances.append(Instance(class_id=class_id, score=1.0, box=box, rings=rings))
    return InferReply(frame_id=0, server_id="edge-0", instances=tuple(instances), timings=_TIMINGS)


def reply_bytes(reply: InferReply) -> int:
    """Size of the encoded reply envelope, bytes."""
    return len(encode_reply(request_id=1, status=StatusCode.OK, message=reply))


def ring_iou(mask: np.ndarray, epsilon_px: float) -> float:
    """IoU of an (H, W) bool mask with its rings rasterised back."""
    height, width = mask.shape
    wire = mask_to_wire(mask, epsilon_px)
    return iou(mask, rings_to_mask(() if wire is None else wire[1], height, width))


def prior_for(instance_id: int, class_id: int, mask: np.ndarray, epsilon_px: float) -> Prior | None:
    """A request Prior for one tracked object's (H, W) bool mask, None when it is empty."""
    wire = mask_to_wire(mask, epsilon_px)
    if wire is None:
        return None
    box, rings = wire
    return Prior(instance_id=instance_id, class_id=class_id, box=box, rings=rings)


def priors_bytes(priors: Sequence[Prior]) -> int:
    """Encoded size of the priors' messages, bytes (what they add to a request, about)."""
    return sum(len(encode_message(p)) for p in priors)
