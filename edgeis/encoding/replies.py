"""What masks cost on the wire: replies (contours and class labels, paper V) and request priors.

A reply instance is built from a mask exactly as the server builds it (``mask_to_rings`` at the
server's ``contour_epsilon_px``, then ``fit_rings`` to the protocol limits); its size is that of
the encoded reply envelope. ``ring_iou`` is the IoU of the rasterised rings with the mask: what the
simplification costs in accuracy.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from edgeis.masks import fit_rings, mask_box, mask_to_rings, rings_to_mask
from edgeis.protocol import (
    InferReply,
    Instance,
    Prior,
    ServerTimings,
    StatusCode,
    encode_message,
    encode_reply,
)
from edgeis.protocol.limits import MAX_RING_POINTS, MAX_RINGS
from edgeis.scoring import iou

_TIMINGS = ServerTimings(queued_ms=0.0, decode_ms=0.0, model_ms=0.0, encode_ms=0.0, batch_size=1)


def mask_rings(mask: np.ndarray, epsilon_px: float) -> list[np.ndarray]:
    """The rings the server would send for an (H, W) bool mask."""
    return fit_rings(
        mask_to_rings(mask, epsilon_px=epsilon_px), max_rings=MAX_RINGS, max_points=MAX_RING_POINTS
    )


def reply_for(masks: Sequence[tuple[int, np.ndarray]], epsilon_px: float) -> InferReply:
    """An InferReply for (class_id, (H, W) bool mask) pairs, score 1.0."""
    instances = []
    for class_id, mask in masks:
        rings = mask_rings(mask, epsilon_px)
        box = mask_box(mask)
        if box is None or not rings:
            continue
        instances.append(Instance(class_id=class_id, score=1.0, box=box, rings=tuple(rings)))
    return InferReply(frame_id=0, server_id="edge-0", instances=tuple(instances), timings=_TIMINGS)


def reply_bytes(reply: InferReply) -> int:
    """Size of the encoded reply envelope, bytes."""
    return len(encode_reply(request_id=1, status=StatusCode.OK, message=reply))


def ring_iou(mask: np.ndarray, epsilon_px: float) -> float:
    """IoU of an (H, W) bool mask with its rings rasterised back."""
    height, width = mask.shape
    return iou(mask, rings_to_mask(mask_rings(mask, epsilon_px), height, width))


def prior_for(instance_id: int, class_id: int, mask: np.ndarray, epsilon_px: float) -> Prior | None:
    """A request Prior for one tracked object's (H, W) bool mask, None when it is empty."""
    rings = mask_rings(mask, epsilon_px)
    box = mask_box(mask)
    if box is None or not rings:
        return None
    return Prior(instance_id=instance_id, class_id=class_id, box=box, rings=tuple(rings))


def priors_bytes(priors: Sequence[Prior]) -> int:
    """Encoded size of the priors' messages, bytes (what they add to a request, about)."""
    return sum(len(encode_message(p)) for p in priors)
