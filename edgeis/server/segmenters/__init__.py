"""Segmenters the server can run, chosen by name.

Modules: ``base`` (the interface the batcher calls, once per batch), ``maskrcnn`` (Mask R-CNN
from a checkpoint, accelerated by the devices' priors when asked), ``oracle`` (ground truth as
the "model run on every frame" of the evaluation).
"""

import dataclasses

from edgeis.server.config import SegmenterConfig
from edgeis.server.segmenters.base import Detection, SegmentationTask, Segmenter, SegmenterError


def build_segmenter(config: SegmenterConfig) -> Segmenter:
    """The segmenter ``config`` names (imports torch only for maskrcnn)."""
    if config.name == "oracle":
        from edgeis.server.models.resize import input_sides
        from edgeis.server.segmenters.oracle import OracleSegmenter

        return OracleSegmenter(
            class_names=config.oracle_class_names,
            latency_ms=config.oracle_latency_ms,
            per_image_ms=config.oracle_per_image_ms,
            cache_bytes=config.oracle_cache_bytes,
            open_on_segment=False,  # the server opens sources in prepare(), off the model thread
            input_sides=input_sides(config.min_size, config.max_size),
        )
    import torch

    if config.torch_threads is not None:  # process-wide: one model per server process
        torch.set_num_threads(config.torch_threads)
    from edgeis.server.hardware import native_bfloat16
    from edgeis.server.segmenters.maskrcnn import MaskRCNNSegmenter

    bf16 = config.backbone_bf16
    if bf16 is None:  # where the hardware has bfloat16 arithmetic, and not with half
        bf16 = not config.half and native_bfloat16(config.device)
    return MaskRCNNSegmenter(dataclasses.replace(config, backbone_bf16=bf16))


__all__ = ["Detection", "SegmentationTask", "Segmenter", "SegmenterError", "build_segmenter"]
