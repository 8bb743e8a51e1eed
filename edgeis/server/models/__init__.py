"""Mask R-CNN models: the compact architecture and the contour-instructed accelerated parts.

Modules: ``compact`` (the bundled default's architecture), ``priors`` (per-image prior regions),
``windows`` (regions -> feature-map windows), ``anchor_placement`` (IV-A: an RPN that runs only on
windows), ``roi_pruning`` (IV-B: RoIHeads that prune proposals by prior region), ``accelerated``
(Mask R-CNN with those two parts replaced, plus optional backbone restriction), ``outputs``
(thresholding one output), ``inputs`` (camera frames as input tensors), ``resize`` (the input
resize's bounds and scaling).
"""
