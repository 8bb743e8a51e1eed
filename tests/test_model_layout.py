"""The memory layouts the server runs Mask R-CNN in: input tensors, channels-last backbone."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from edgeis.server.models.compact import build_compact_maskrcnn
from edgeis.server.models.inputs import image_tensor
from edgeis.server.segmenters.maskrcnn import serving_layout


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


def test_serving_layout_keeps_the_outputs_and_hands_on_contiguous_maps() -> None:
    torch.manual_seed(0)
    stock = build_compact_maskrcnn(3, min_size=96, max_size=128).eval()
    served = serving_layout(copy.deepcopy(stock), torch.device("cpu"))
    conv = served.backbone.body.get_submodule("stem.0").weight
    assert conv.is_contiguous(memory_format=torch.channels_last) and not conv.is_contiguous()
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in served.backbone.modules())
    image = torch.rand(3, 96, 128)
    with torch.inference_mode():
        batch, _ = served.transform([image])
        maps = served.backbone(batch.tensors)
        assert all(m.is_contiguous() for m in maps.values())
        expected = stock.backbone(batch.tensors)
        for name, m in maps.items():
            torch.testing.assert_close(m, expected[name], atol=1e-4, rtol=1e-4)
        a, b = stock([image])[0], served([image])[0]
    assert len(a["boxes"]) > 0 and a["boxes"].shape == b["boxes"].shape
    torch.testing.assert_close(a["boxes"], b["boxes"], atol=1e-3, rtol=1e-4)


def test_bfloat16_backbone_hands_on_full_precision_maps_and_boxes() -> None:
    torch.manual_seed(0)
    stock = build_compact_maskrcnn(3, min_size=96, max_size=128).eval()
    served = serving_layout(copy.deepcopy(stock), torch.device("cpu"), backbone_bf16=True)
    assert {p.dtype for p in served.backbone.parameters()} == {torch.bfloat16}
    assert {p.dtype for p in served.roi_heads.parameters()} == {torch.float32}
    image = torch.rand(3, 96, 128)
    with torch.inference_mode():
        batch, _ = served.transform([image])
        maps = served.backbone(batch.tensors)
        expected = stock.backbone(batch.tensors)
        for name, m in maps.items():
            assert m.dtype == torch.float32 and m.is_contiguous()
            # bfloat16 keeps 8 bits of mantissa: each map is close to the float32 one, not equal.
            error = (m - expected[name]).abs().max() / expected[name].abs().max()
            assert 0.0 < float(error) < 0.05, name
        output = served([image])[0]
    assert output["boxes"].dtype == torch.float32 and output["masks"].dtype == torch.float32


def test_bfloat16_backbone_and_half_precision_exclude_each_other(tmp_path) -> None:
    from edgeis.server.config import SegmenterConfig
    from edgeis.server.segmenters.maskrcnn import MaskRCNNConfig

    with pytest.raises(ValueError, match="exclude each other"):
        MaskRCNNConfig(weights=tmp_path / "w.pt", half=True, backbone_bf16=True)
    with pytest.raises(ValueError, match="exclude each other"):
        SegmenterConfig(half=True, backbone_bf16=True)


def test_backbone_bf16_flag_reaches_the_segmenter_config() -> None:
    from edgeis.server.daemon import build_parser, config_from_args

    parser = build_parser()
    assert config_from_args(parser.parse_args(["--backbone-bf16"])).segmenter.backbone_bf16
    assert not config_from_args(parser.parse_args([])).segmenter.backbone_bf16


def test_serving_layout_folds_resnet50_batch_norms_and_refuses_a_training_model() -> None:
    from edgeis.server.segmenters.maskrcnn import build_maskrcnn

    torch.manual_seed(0)
    stock = build_maskrcnn("resnet50-fpn", 3, min_size=96, max_size=128).eval()
    served = serving_layout(copy.deepcopy(stock), torch.device("cpu"))
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in served.backbone.modules())
    batch = torch.rand(1, 3, 96, 128)
    with torch.inference_mode():
        maps, expected = served.backbone(batch), stock.backbone(batch)
    for name, m in maps.items():  # folding reorders float sums: equal to rounding
        torch.testing.assert_close(m, expected[name], atol=1e-3, rtol=1e-3)
    with pytest.raises(ValueError, match="eval model"):
        serving_layout(stock.train(), torch.device("cpu"))
