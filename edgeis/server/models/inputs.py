"""Camera frames as a Mask R-CNN's input tensors."""

from __future__ import annotations

import numpy as np
import torch


def image_tensor(
    image_bgr: np.ndarray,
    device: torch.device | None = None,
    dtype: torch.dtype = torch.float32,
) -> torch.Tensor:
    """(H, W, 3) uint8 BGR -> (3, H, W) contiguous RGB in [0, 1] on ``device`` (default: the
    CPU), what torchvision detection takes.

    The planes are laid out in numpy before the tensor is made (one uint8 copy): a permuted
    view of the interleaved image is channels-last in memory, and the detection transform's
    normalisation and resize take longer on it for the same values (``python -m
    edgeis.bench.layout``: 0.62-0.74 x the time on one core of this project's CPU, 3 ms
    of the bundled model's call).
    """
    if image_bgr.ndim != 3 or image_bgr.shape[2] != 3 or image_bgr.dtype != np.uint8:
        raise ValueError(
            f"expected an (H, W, 3) uint8 BGR image, got {image_bgr.shape} {image_bgr.dtype}"
        )
    planes = np.ascontiguousarray(image_bgr.transpose(2, 0, 1)[::-1])  # (3, H, W) RGB
    return torch.from_numpy(planes).to(device=device).to(dtype).div_(255.0)
