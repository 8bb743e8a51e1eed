"""Mask R-CNN models: the compact architecture and the contour-instructed accelerated parts.

Modules: ``compact`` (the bundled default's architecture), ``priors`` (a frame's prior regions as
the per-image dicts torchvision takes for targets), ``windows`` (regions -> feature-map windows),
``anchor_placement`` (IV-A: an RPN that runs only on windows), ``fast_nms`` (Fast NMS, which IV-B
applies to new content), ``roi_pruning`` (IV-B: RoIHeads that prune proposals by prior region),
``backbone_crop`` (beyond the paper: the backbone on the crop around the regions),
``accelerated`` (``accelerate``: Mask R-CNN with those parts replaced), ``stage_timing`` (stage
times by forward hooks, attached by whoever reads them), ``outputs`` (thresholding one output),
``inputs`` (camera frames as input tensors), ``resize`` (the input resize's bounds and scaling),
``settings`` (how a model is served and accelerated, as config data that imports no torch).
"""
