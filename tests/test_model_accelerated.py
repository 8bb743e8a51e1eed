"""Contour-instructed Mask R-CNN: exact vanilla fallback, windowed RPN, RoI pruning, shapes."""

from __future__ import annotations

import pytest
import torch
from torchvision.ops import box_iou

from edgeis.server.models.accelerated import (
    VANILLA,
    AcceleratedMaskRCNN,
    AccelerationConfig,
    StageTimes,
)
from edgeis.server.models.anchor_placement import AnchorPlacementConfig
from edgeis.server.models.compact import build_compact_maskrcnn
from edgeis.server.models.priors import ImagePriors
from edgeis.server.models.roi_pruning import RoIPruningConfig, fast_nms, prune_proposals
from edgeis.server.models.windows import box_windows, disjoint_windows, window_area

H, W = 120, 160


@pytest.fixture(scope="module")
def models() -> tuple[torch.nn.Module, AcceleratedMaskRCNN]:
    torch.manual_seed(0)
    model = build_compact_maskrcnn(3, min_size=100, max_size=160).eval()
    model.roi_heads.score_thresh = 0.0  # an untrained model scores low: keep its detections
    model.roi_heads.detections_per_img = 10
    return model, AcceleratedMaskRCNN.from_model(model, AccelerationConfig())


@pytest.fixture(scope="module")
def images() -> list[torch.Tensor]:
    generator = torch.Generator().manual_seed(1)
    return [torch.rand(3, H, W, generator=generator) for _ in range(2)]


def test_without_priors_output_is_vanilla_exactly(models, images) -> None:
    vanilla, accelerated = models
    with torch.no_grad():
        expected = vanilla(images)
        plain = accelerated(images)
        timed = accelerated(images, priors=[None, None], times=StageTimes())
    for want, *got in zip(expected, plain, timed, strict=True):
        for output in got:
            assert output.keys() == want.keys()
            for key in want:
                assert torch.equal(output[key], want[key]), key


def test_output_shapes_and_dtypes(models, images) -> None:
    _, accelerated = models
    priors = [
        ImagePriors.build([(1, (20.0, 20.0, 60.0, 80.0))], [(100.0, 10.0, 150.0, 50.0)]),
        None,
    ]
    with torch.no_grad():
        outputs = accelerated(images, priors=priors)
    for output in outputs:
        n = output["boxes"].shape[0]
        assert output["boxes"].shape == (n, 4) and output["boxes"].dtype == torch.float32
        assert output["labels"].shape == (n,) and output["labels"].dtype == torch.int64
        assert output["scores"].shape == (n,) and output["scores"].dtype == torch.float32
        assert output["masks"].shape == (n, 1, H, W) and output["masks"].dtype == torch.float32


def test_windowed_rpn_evaluates_fewer_cells_and_matches_full_map_head(models, images) -> None:
    _, accelerated = models
    rpn = accelerated.rpn
    batch, _ = accelerated.transform(images[:1])
    features = accelerated.backbone(batch.tensors)
    prior = ImagePriors.build([(1, (10.0, 10.0, 40.0, 40.0))])
    maps = [m[0] for m in features.values()]
    grids = [tuple(m.shape[-2:]) for m in maps]
    size = batch.tensors.shape[-2:]
    strides = [(size[0] // g[0], size[1] // g[1]) for g in grids]
    windows = [[(2, 6, 3, 9), (0, 1, 0, 2)], [(0, 3, 1, 4)]] + [[] for _ in grids[2:]]
    with torch.no_grad():
        full = rpn.propose(batch, features, [None])
        windowed = rpn.propose(batch, features, [prior.scaled(1.0, 1.0, torch.device("cpu"))])
        stock, _ = rpn(batch, features)
        logits, deltas, anchors, counts = rpn._image_outputs(maps, windows, strides)
        all_anchors = rpn.anchor_generator(batch, list(features.values()))[0]
        head_logits, head_deltas = rpn.head([m[None] for m in maps[:2]])
    assert windowed.cells[0] < full.cells[0]
    torch.testing.assert_close(full.boxes[0], stock[0])
    a = rpn.anchor_generator.num_anchors_per_location()[0]
    expected_logits, expected_anchors, expected_deltas = [], [], []
    offset = 0
    for level, level_windows in enumerate(windows[:2]):
        h, w = grids[level]
        level_logits = head_logits[level][0].permute(1, 2, 0)  # (H, W, A)
        level_deltas = head_deltas[level][0].view(a, 4, h, w).permute(2, 3, 0, 1)
        level_anchors = all_anchors[offset : offset + h * w * a].view(h, w, a, 4)
        for y0, y1, x0, x1 in level_windows:
            expected_logits.append(level_logits[y0:y1, x0:x1].reshape(-1))
            expected_deltas.append(level_deltas[y0:y1, x0:x1].reshape(-1, 4))
            expected_anchors.append(level_anchors[y0:y1, x0:x1].reshape(-1, 4))
        offset += h * w * a
    torch.testing.assert_close(logits, torch.cat(expected_logits), atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(deltas, torch.cat(expected_deltas), atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(anchors, torch.cat(expected_anchors))
    assert counts == [(24 + 2) * a, 9 * a, 0, 0, 0][: len(grids)]


def test_priors_covering_most_cells_fall_back_to_the_stock_rpn(models, images) -> None:
    _, accelerated = models
    rpn = accelerated.rpn
    batch, _ = accelerated.transform(images[:1])
    features = accelerated.backbone(batch.tensors)
    h, w = batch.image_sizes[0]
    half = ImagePriors.build([(1, (0.0, 0.0, w / 2, float(h)))])
    with torch.no_grad():
        stock, _ = rpn(batch, features)
        windowed = rpn.propose(batch, features, [half])
        fallback = rpn.propose(
            batch, features, [half], AnchorPlacementConfig(fallback_coverage=0.3)
        )
    total = sum(m.shape[-2] * m.shape[-1] for m in features.values())
    assert 0.3 * total < windowed.cells[0] < total
    assert fallback.cells == [total]
    torch.testing.assert_close(fallback.boxes[0], stock[0])
    assert fallback.scores[0].shape == (stock[0].shape[0],)


def test_disjoint_windows_tile_the_union_exactly() -> None:
    generator = torch.Generator().manual_seed(3)
    for _ in range(50):
        corners = torch.randint(0, 20, (4, 2), generator=generator)
        sizes = torch.randint(1, 9, (4, 2), generator=generator)
        windows = [
            (int(y), int(y + dy), int(x), int(x + dx))
            for (y, x), (dy, dx) in zip(corners, sizes, strict=True)
        ]
        tiled = disjoint_windows(windows)
        covered = [(y, x) for y0, y1, x0, x1 in tiled for y in range(y0, y1) for x in range(x0, x1)]
        union = {(y, x) for y0, y1, x0, x1 in windows for y in range(y0, y1) for x in range(x0, x1)}
        assert len(covered) == len(set(covered)) == len(union) == window_area(tiled)
        assert set(covered) == union
    two_objects = torch.tensor([[0.0, 0.0, 16.0, 16.0], [48.0, 48.0, 64.0, 64.0]])
    assert box_windows(two_objects, (8, 8), (8, 8), 0) == [(0, 3, 0, 3), (6, 8, 6, 8)]


def test_priors_covering_whole_objects_find_them(models, images) -> None:
    # The untrained model's objectness is flat, so windows admit proposals that vanilla's global
    # top-n left out and that may out-score its lesser detections: check its best detection.
    vanilla, accelerated = models
    with torch.no_grad():
        expected = vanilla(images[:1])[0]
    box, label = expected["boxes"][0], int(expected["labels"][0])
    priors = ImagePriors.build([(label, tuple(box.tolist()))], [(120.0, 80.0, 150.0, 110.0)])
    times = StageTimes()
    with torch.no_grad():
        found = accelerated(images[:1], priors=[priors], times=times)[0]
    iou = box_iou(box[None], found["boxes"])[0]
    assert float(iou.max()) > 0.9
    assert int(found["labels"][iou.argmax()]) == label
    assert times.rois < 300
    assert 0 < times.rpn_cells < times.rpn_cells_total


def test_stock_rpn_counts_every_cell(models, images) -> None:
    _, accelerated = models
    times = StageTimes()
    with torch.no_grad():
        accelerated.infer(images, [None, None], times, VANILLA)
        batch, _ = accelerated.transform(images)
        features = accelerated.backbone(batch.tensors)
    cells = sum(m.shape[-2] * m.shape[-1] for m in features.values())
    assert times.rpn_cells == times.rpn_cells_total == 2 * cells


def test_backbone_restriction_keeps_boxes_in_frame_coordinates(models, images) -> None:
    _, accelerated = models
    prior = ImagePriors.build([(1, (100.0, 70.0, 140.0, 110.0))])
    config = AccelerationConfig(backbone=True, backbone_pad_min_px=8.0)
    times = StageTimes()
    with torch.no_grad():
        output = accelerated(images[:1], priors=[prior], times=times, acceleration=config)[0]
    assert times.rois > 0
    assert output["masks"].shape[-2:] == (H, W)
    assert len(output["boxes"]) > 0  # score threshold 0: the crop's detections come back
    assert float(output["boxes"][:, 2].max()) > 60.0  # not stuck at the crop's origin


def test_batch_of_mixed_clients_matches_single_calls(models, images) -> None:
    _, accelerated = models
    priors = [ImagePriors.build([(2, (30.0, 30.0, 90.0, 100.0))]), None]
    with torch.no_grad():
        batched = accelerated.infer(images, priors, StageTimes(), AccelerationConfig())
        single = [
            accelerated.infer([im], [p], StageTimes(), AccelerationConfig())[0]
            for im, p in zip(images, priors, strict=True)
        ]
    for a, b in zip(batched, single, strict=True):
        torch.testing.assert_close(a["scores"], b["scores"], atol=1e-4, rtol=1e-4)


def test_vanilla_config_ignores_priors(models, images) -> None:
    vanilla, accelerated = models
    prior = ImagePriors.build([(1, (0.0, 0.0, 10.0, 10.0))])
    with torch.no_grad():
        expected = vanilla(images[:1])[0]
        got = accelerated.infer(images[:1], [prior], StageTimes(), VANILLA)[0]
    assert torch.equal(expected["boxes"], got["boxes"])


def test_pruning_rules() -> None:
    boxes = torch.tensor([[0.0, 0, 10, 10], [1, 1, 10, 10], [20, 20, 30, 30]])
    assert sorted(fast_nms(boxes, torch.tensor([0.9, 0.8, 0.7]), 0.5).tolist()) == [0, 2]
    prior = ImagePriors.build([(1, (0.0, 0.0, 40.0, 40.0))], [(100.0, 100.0, 140.0, 140.0)])
    proposals = torch.tensor(
        [
            [0.0, 0.0, 40.0, 40.0],  # the object: kept
            [2.0, 2.0, 38.0, 42.0],  # a near copy: kept (its score does not decide)
            [10.0, 10.0, 18.0, 18.0],  # a part of it (IoU 0.04): pruned
            [100.0, 100.0, 140.0, 140.0],  # new content: Fast NMS keeps the best
            [101.0, 101.0, 140.0, 140.0],  # its duplicate: suppressed
        ]
    )
    scores = torch.tensor([0.2, 0.9, 0.95, 0.8, 0.7])
    config = RoIPruningConfig(known_min_iou=0.3, fast_nms_iou=0.7)
    kept = prune_proposals(proposals, scores, prior, config).tolist()
    assert kept == [1, 3, 0]


def test_priors_all_past_the_image_edge_search_the_whole_frame(models, images) -> None:
    """A tracked object that left the view: its prior lies past the image, no window is left,
    and the RPN searches the whole image as without priors (not an empty-window crash)."""
    _, accelerated = models
    beyond = [
        ImagePriors.build([(1, (10.0, H + 20.0, 40.0, H + 50.0))], [(W + 20.0, 0.0, W + 30.0, 9.0)])
    ]
    stats = StageTimes()
    with torch.no_grad():
        got = accelerated(images[:1], priors=beyond, times=stats)[0]
    assert stats.rpn_cells == stats.rpn_cells_total  # the stock RPN ran on every cell
    n = got["boxes"].shape[0]
    assert n > 0 and got["masks"].shape == (n, 1, H, W)
