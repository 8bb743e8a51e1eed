"""Camera frames as Mask R-CNN input tensors."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from edgeis.server.models.inputs import image_tensor


def test_image_tensor_is_contiguous_rgb_planes_in_unit_range() -> None:
    rng = np.random.default_rng(3)
    bgr = rng.integers(0, 256, (5, 7, 3), dtype=np.uint8)
    tensor = image_tensor(bgr)
    assert tensor.shape == (3, 5, 7) and tensor.dtype == torch.float32
    assert tensor.is_contiguous()
    for plane, channel in ((0, 2), (1, 1), (2, 0)):  # R, G, B from BGR
        expected = torch.from_numpy(bgr[:, :, channel].astype(np.float32) / 255.0)
        torch.testing.assert_close(tensor[plane], expected)


def test_image_tensor_takes_the_dtype_asked_for() -> None:
    bgr = np.full((2, 3, 3), 255, np.uint8)
    tensor = image_tensor(bgr, dtype=torch.float16)
    assert tensor.dtype == torch.float16 and bool((tensor == 1.0).all())


@pytest.mark.parametrize(
    "image",
    [np.zeros((4, 4), np.uint8), np.zeros((4, 4, 4), np.uint8), np.zeros((4, 4, 3), np.float32)],
)
def test_image_tensor_refuses_what_is_not_a_bgr_frame(image: np.ndarray) -> None:
    with pytest.raises(ValueError, match="uint8 BGR"):
        image_tensor(image)
