"""Contour-instructed Mask R-CNN (paper IV): torchvision's Mask R-CNN with its RPN replaced by
``PriorGuidedRPN`` (dynamic anchor placement) and its RoI heads by ``PriorGuidedRoIHeads`` (RoI
pruning), plus, beyond the paper and behind its own flag, backbone restriction
(``BackboneCropRCNN``: when an image's regions cover a small part of it, the backbone runs on the
padded crop around them only).

``accelerate(model, config)`` builds it from a torchvision Mask R-CNN, sharing the weights: the
state dict is the stock model's, so any Mask R-CNN checkpoint loads. It is called as torchvision's
model is called: ``model(images)``, or ``model(images, priors)`` in eval mode with one priors
dict per image (``edgeis.server.models.priors``) passed where training passes targets, so one
call serves a batch of frames from different clients. Without priors, and in training, it is
exactly the stock Mask R-CNN. Stage timing is attached from outside (``stage_timing``).
"""

from __future__ import annotations

from torchvision.models.detection.generalized_rcnn import GeneralizedRCNN

from edgeis.server.models.anchor_placement import PriorGuidedRPN
from edgeis.server.models.backbone_crop import BackboneCropRCNN
from edgeis.server.models.roi_pruning import PriorGuidedRoIHeads
from edgeis.server.models.settings import AccelerationConfig


def accelerate(model: GeneralizedRCNN, config: AccelerationConfig | None = None) -> GeneralizedRCNN:
    """``model`` (a torchvision Mask R-CNN) with the parts ``config`` turns on replaced; the
    parts it leaves, and all weights, are shared with ``model``, which is left as it was."""
    config = config or AccelerationConfig()
    rpn = PriorGuidedRPN.from_rpn(model.rpn, config.placement) if config.anchors else model.rpn
    roi_heads = (
        PriorGuidedRoIHeads.from_roi_heads(model.roi_heads, config.roi_pruning)
        if config.pruning
        else model.roi_heads
    )
    if config.backbone:
        accelerated: GeneralizedRCNN = BackboneCropRCNN(
            model.backbone,
            rpn,
            roi_heads,
            model.transform,
            pad_fraction=config.backbone_pad_fraction,
            pad_min_px=config.backbone_pad_min_px,
            max_coverage=config.backbone_max_coverage,
        )
    else:
        accelerated = GeneralizedRCNN(model.backbone, rpn, roi_heads, model.transform)
    accelerated.train(model.training)
    return accelerated
