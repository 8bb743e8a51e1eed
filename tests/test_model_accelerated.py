"""Contour-instructed Mask R-CNN: exact vanilla fallback, windowed RPN, RoI pruning, shapes,
torchvision's call contracts, stage timing by hooks."""

from __future__ import annotations

import dataclasses

import pytest
import torch
from torchvision.models.detection.generalized_rcnn import GeneralizedRCNN
from torchvision.ops import box_iou

from edgeis.server.models.accelerated import accelerate
from edgeis.server.models.anchor_placement import PriorGuidedRPN
from edgeis.server.models.compact import build_compact_maskrcnn
from edgeis.server.models.fast_nms import fast_nms, fast_nms_ranked
from edgeis.server.models.priors import prior_targets
from edgeis.server.models.roi_pruning import prune_proposals
from edgeis.server.models.settings import (
    VANILLA,
    AccelerationConfig,
    AnchorPlacementConfig,
    RoIPruningConfig,
)
from edgeis.server.models.stage_timing import StageTimer
from edgeis.server.models.windows import (
    box_rectangles,
    disjoint_windows,
    union_area,
    window_area,
)

H, W = 120, 160
NONE = prior_targets([])  # an image without priors: searched whole


@pytest.fixture(scope="module")
def models() -> tuple[torch.nn.Module, GeneralizedRCNN]:
    torch.manual_seed(0)
    model = build_compact_maskrcnn(3, min_size=100, max_size=160).eval()
    model.roi_heads.score_thresh = 0.0  # an untrained model scores low: keep its detections
    model.roi_heads.detections_per_img = 10
    return model, accelerate(model, AccelerationConfig())


@pytest.fixture(scope="module")
def images() -> list[torch.Tensor]:
    generator = torch.Generator().manual_seed(1)
    return [torch.rand(3, H, W, generator=generator) for _ in range(2)]


def timed(model: GeneralizedRCNN, *args):
    """``model(*args)`` and the stage times of that call (hooks attached for it only)."""
    timer = StageTimer().attach(model)
    try:
        with torch.no_grad():
            output = model(*args)
    finally:
        timer.detach()
    return output, timer.take()


def test_accelerated_model_shares_the_stock_state_dict(models) -> None:
    vanilla, accelerated = models
    assert accelerated.state_dict().keys() == vanilla.state_dict().keys()
    assert accelerated.backbone is vanilla.backbone and accelerated.transform is vanilla.transform
    assert isinstance(accelerated.rpn, PriorGuidedRPN)
    assert type(vanilla.rpn) is not PriorGuidedRPN  # the model given is left as it was


def test_without_priors_output_is_vanilla_exactly(models, images) -> None:
    vanilla, accelerated = models
    with torch.no_grad():
        expected = vanilla(images)
        plain = accelerated(images)
        empty = accelerated(images, [NONE, NONE])
    for want, *got in zip(expected, plain, empty, strict=True):
        for output in got:
            assert output.keys() == want.keys()
            for key in want:
                assert torch.equal(output[key], want[key]), key


def test_training_is_the_stock_forward(models, images) -> None:
    """With targets in training mode, the parts compute torchvision's losses."""
    _, accelerated = models
    targets = [
        {"boxes": torch.tensor([[20.0, 20.0, 60.0, 80.0]]), "labels": torch.tensor([1]),
         "masks": torch.zeros(1, H, W, dtype=torch.uint8)}
        for _ in images
    ]  # fmt: skip
    targets[0]["masks"][0, 20:80, 20:60] = 1
    targets[1]["masks"][0, 20:80, 20:60] = 1
    accelerated.train()
    try:
        losses = accelerated(images, targets)
    finally:
        accelerated.eval()
    assert {"loss_objectness", "loss_rpn_box_reg", "loss_classifier", "loss_mask"} <= set(losses)


def test_output_shapes_and_dtypes(models, images) -> None:
    _, accelerated = models
    priors = [prior_targets([(1, (20.0, 20.0, 60.0, 80.0))], [(100.0, 10.0, 150.0, 50.0)]), NONE]
    with torch.no_grad():
        outputs = accelerated(images, priors)
    for output in outputs:
        n = output["boxes"].shape[0]
        assert output["boxes"].shape == (n, 4) and output["boxes"].dtype == torch.float32
        assert output["labels"].shape == (n,) and output["labels"].dtype == torch.int64
        assert output["scores"].shape == (n,) and output["scores"].dtype == torch.float32
        assert output["masks"].shape == (n, 1, H, W) and output["masks"].dtype == torch.float32


def test_priors_that_do_not_fit_the_batch_are_refused(models, images) -> None:
    _, accelerated = models
    one = prior_targets([(1, (20.0, 20.0, 60.0, 80.0))])
    batch, _ = accelerated.transform(images)
    features = accelerated.backbone(batch.tensors)
    with pytest.raises(ValueError, match="2 images but 1 prior sets"):
        accelerated.rpn(batch, features, [one])
    with pytest.raises(ValueError, match="need 'boxes' and 'labels'"):
        accelerated.rpn(batch, features, [one, {"boxes": one["boxes"]}])


def test_priors_without_area_are_left_out() -> None:
    priors = prior_targets([(1, (5.0, 5.0, 5.0, 9.0)), (2, (0.0, 0.0, 4.0, 4.0))], [(1, 1, 9, 1.5)])
    assert priors["labels"].tolist() == [2]
    assert priors["boxes"].tolist() == [[0.0, 0.0, 4.0, 4.0]]


def test_windowed_rpn_evaluates_fewer_cells_and_matches_full_map_head(models, images) -> None:
    _, accelerated = models
    rpn = accelerated.rpn
    batch, _ = accelerated.transform(images[:1])
    features = accelerated.backbone(batch.tensors)
    prior = prior_targets([(1, (10.0, 10.0, 40.0, 40.0))])
    maps = [m[0] for m in features.values()]
    grids = [tuple(m.shape[-2:]) for m in maps]
    size = batch.tensors.shape[-2:]
    strides = [(size[0] // g[0], size[1] // g[1]) for g in grids]
    windows = [[(2, 6, 3, 9), (0, 1, 0, 2)], [(0, 3, 1, 4)]] + [[] for _ in grids[2:]]
    with torch.no_grad():
        full, full_losses = rpn(batch, features, [NONE])
        windowed, _ = rpn(batch, features, [prior])
        stock, _ = super(PriorGuidedRPN, rpn).forward(batch, features)
        logits, deltas, anchors, counts = rpn._image_outputs(maps, windows, strides)
        all_anchors = rpn.anchor_generator(batch, list(features.values()))[0]
        head_logits, head_deltas = rpn.head([m[None] for m in maps[:2]])
    assert full_losses == {}
    assert (
        rpn.evaluated_cells(batch, features, [prior])[0]
        < rpn.evaluated_cells(batch, features, [NONE])[0]
    )
    assert len(windowed[0]) > 0
    torch.testing.assert_close(full[0], stock[0])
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


def test_windowed_proposals_come_best_first(models) -> None:
    """RoI pruning reads objectness from the order: the windowed selection keeps the stock's."""
    rpn = models[1].rpn
    boxes = torch.tensor([[float(20 * i), 0.0, float(20 * i + 10), 10.0] for i in range(6)])
    logits = torch.tensor([0.1, 2.0, -1.0, 3.0, 0.5, 1.0])
    kept = rpn._select(boxes, logits, [3, 3], (100, 200), 1.0)
    assert kept[:, 0].tolist() == [60.0, 20.0, 100.0, 80.0, 0.0, 40.0]


def test_priors_covering_most_cells_fall_back_to_the_stock_rpn(models, images) -> None:
    _, accelerated = models
    rpn = accelerated.rpn
    fallback_rpn = PriorGuidedRPN.from_rpn(rpn, AnchorPlacementConfig(fallback_coverage=0.3))
    batch, _ = accelerated.transform(images[:1])
    features = accelerated.backbone(batch.tensors)
    h, w = batch.image_sizes[0]
    half = [prior_targets([(1, (0.0, 0.0, w / 2, float(h)))])]
    with torch.no_grad():
        stock, _ = super(PriorGuidedRPN, rpn).forward(batch, features)
        fallback, _ = fallback_rpn(batch, features, half)
    total = sum(m.shape[-2] * m.shape[-1] for m in features.values())
    assert 0.3 * total < rpn.evaluated_cells(batch, features, half)[0] < total
    assert fallback_rpn.evaluated_cells(batch, features, half) == [total]
    torch.testing.assert_close(fallback[0], stock[0])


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
        assert union_area(windows, (30, 30)) == len(union)  # the count without the tiling
    two_objects = torch.tensor([[0.0, 0.0, 16.0, 16.0], [48.0, 48.0, 64.0, 64.0]])
    rectangles = box_rectangles(two_objects, (8, 8), (8, 8), 0)
    assert disjoint_windows(rectangles) == [(0, 3, 0, 3), (6, 8, 6, 8)]


def test_priors_covering_whole_objects_find_them(models, images) -> None:
    # The untrained model's objectness is flat, so windows admit proposals that vanilla's global
    # top-n left out and that may out-score its lesser detections: check its best detection.
    vanilla, accelerated = models
    with torch.no_grad():
        expected = vanilla(images[:1])[0]
    box, label = expected["boxes"][0], int(expected["labels"][0])
    priors = prior_targets([(label, tuple(box.tolist()))], [(120.0, 80.0, 150.0, 110.0)])
    output, times = timed(accelerated, images[:1], [priors])
    found = output[0]
    iou = box_iou(box[None], found["boxes"])[0]
    assert float(iou.max()) > 0.9
    assert int(found["labels"][iou.argmax()]) == label
    assert 0 < times.rois < 300
    assert 0 < times.rpn_cells < times.rpn_cells_total
    assert times.backbone_ms > 0 and times.rpn_ms > 0 and times.heads_ms > 0


def test_stock_rpn_counts_every_cell(models, images) -> None:
    vanilla, accelerated = models
    _, times = timed(accelerate(vanilla, VANILLA), images, [NONE, NONE])
    _, plain = timed(accelerated, images)
    batch, _ = accelerated.transform(images)
    with torch.no_grad():
        features = accelerated.backbone(batch.tensors)
    cells = sum(m.shape[-2] * m.shape[-1] for m in features.values())
    assert times.rpn_cells == times.rpn_cells_total == 2 * cells
    assert plain.rpn_cells == plain.rpn_cells_total == 2 * cells
    assert times.rois == plain.rois == 2 * vanilla.rpn.post_nms_top_n()


def test_a_timer_hooks_shared_parts_once_and_detaches(models, images) -> None:
    vanilla, accelerated = models
    timer = StageTimer().attach(accelerated).attach(accelerate(vanilla, VANILLA))
    with torch.no_grad():
        accelerated(images[:1])
    once = timer.take()
    assert once.rois == vanilla.rpn.post_nms_top_n()  # the shared box RoI pool counted once
    timer.detach()
    with torch.no_grad():
        accelerated(images[:1])
    assert timer.take().rois == 0


def test_backbone_restriction_keeps_boxes_in_frame_coordinates(models, images) -> None:
    vanilla, _ = models
    prior = prior_targets([(1, (100.0, 70.0, 140.0, 110.0))])
    restricted = accelerate(vanilla, AccelerationConfig(backbone=True, backbone_pad_min_px=8.0))
    outputs, times = timed(restricted, images[:1], [prior])
    output = outputs[0]
    assert times.rois > 0
    assert times.rpn_cells_total < timed(restricted, images[:1])[1].rpn_cells_total  # a crop
    assert output["masks"].shape[-2:] == (H, W)
    assert len(output["boxes"]) > 0  # score threshold 0: the crop's detections come back
    assert float(output["boxes"][:, 2].max()) > 60.0  # not stuck at the crop's origin


def test_batch_of_mixed_clients_matches_single_calls(models, images) -> None:
    _, accelerated = models
    priors = [prior_targets([(2, (30.0, 30.0, 90.0, 100.0))]), NONE]
    with torch.no_grad():
        batched = accelerated(images, priors)
        single = [accelerated([im], [p])[0] for im, p in zip(images, priors, strict=True)]
    for a, b in zip(batched, single, strict=True):
        torch.testing.assert_close(a["scores"], b["scores"], atol=1e-4, rtol=1e-4)


def test_vanilla_config_ignores_priors(models, images) -> None:
    vanilla, _ = models
    prior = prior_targets([(1, (0.0, 0.0, 10.0, 10.0))])
    with torch.no_grad():
        expected = vanilla(images[:1])[0]
        got = accelerate(vanilla, VANILLA)(images[:1], [prior])[0]
    assert torch.equal(expected["boxes"], got["boxes"])


def test_fast_nms_drops_boxes_a_higher_one_overlaps() -> None:
    boxes = torch.tensor([[0.0, 0, 10, 10], [1, 1, 10, 10], [20, 20, 30, 30], [21, 21, 30, 30]])
    scores = torch.tensor([0.9, 0.8, 0.7, 0.95])
    assert fast_nms(boxes, scores, 0.5).tolist() == [3, 0]
    assert fast_nms_ranked(boxes, 0.5).tolist() == [0, 2]
    # Unlike greedy NMS, a suppressed box still suppresses: the third is dropped by the second.
    chain = torch.tensor([[0.0, 0, 10, 10], [3, 0, 13, 10], [6, 0, 16, 10]])
    assert fast_nms_ranked(chain, 0.4).tolist() == [0]
    assert fast_nms_ranked(torch.zeros(0, 4), 0.5).tolist() == []


def test_pruning_rules() -> None:
    prior = prior_targets([(1, (0.0, 0.0, 40.0, 40.0))], [(100.0, 100.0, 140.0, 140.0)])
    proposals = torch.tensor(  # best first, as the RPN gives them
        [
            [10.0, 10.0, 18.0, 18.0],  # inside the object's region, IoU 0.04 with its box
            [2.0, 2.0, 38.0, 42.0],  # a near copy: kept (its rank does not decide)
            [100.0, 100.0, 140.0, 140.0],  # new content: Fast NMS keeps the best
            [101.0, 101.0, 140.0, 140.0],  # its duplicate: suppressed
            [0.0, 0.0, 40.0, 40.0],  # the object: kept
            [3.0, 3.0, 37.0, 37.0],  # a copy beyond known_top_k = 2
        ]
    )
    config = RoIPruningConfig(known_min_iou=0.3, known_top_k=2, fast_nms_iou=0.7)
    # The small box may be another object in front of the known one: it is not pruned with the
    # known object's far proposals but competes with the unknown ones.
    assert prune_proposals(proposals, prior, config).tolist() == [0, 1, 2, 4]
    # The unknown ones share unknown_top_k, best first.
    one = dataclasses.replace(config, unknown_top_k=1)
    assert prune_proposals(proposals, prior, one).tolist() == [0, 1, 4]


def _prune_region_by_region(boxes, priors, config):
    """The pruning rule written out one region at a time: the reference for the one-pass code."""
    from edgeis.server.models.priors import UNKNOWN_CLASS, padded_boxes

    regions, labels = priors["boxes"], priors["labels"]
    areas = padded_boxes(regions, config.pad_fraction, config.pad_min_px)
    cx, cy = (boxes[:, 0] + boxes[:, 2]) / 2, (boxes[:, 1] + boxes[:, 3]) / 2
    ious = box_iou(boxes, regions)
    kept, unknown = [], []
    by_region: dict[int, list[int]] = {}
    for i in range(len(boxes)):
        inside = [
            r
            for r in range(len(regions))
            if areas[r, 0] <= cx[i] <= areas[r, 2] and areas[r, 1] <= cy[i] <= areas[r, 3]
        ]
        if not inside:
            unknown.append(i)
            continue
        r = max(inside, key=lambda r: (float(ious[i, r]), -r))  # the first of equal overlaps
        if int(labels[r]) == UNKNOWN_CLASS or float(ious[i, r]) < config.known_min_iou:
            unknown.append(i)
        else:
            by_region.setdefault(r, []).append(i)
    for r, members in by_region.items():
        kept += sorted(members, key=lambda i: (-float(ious[i, r]), i))[: config.known_top_k]
    if unknown:
        survivors = fast_nms_ranked(boxes[unknown], config.fast_nms_iou)
        kept += [unknown[int(j)] for j in survivors[: config.unknown_top_k]]
    return sorted(kept)


def test_pruning_in_one_pass_keeps_what_the_rule_keeps_region_by_region() -> None:
    generator = torch.Generator().manual_seed(3)
    for trial in range(20):
        corners = torch.rand(200, 2, generator=generator) * 280
        sides = 8 + torch.rand(200, 2, generator=generator) * 90
        proposals = torch.cat([corners, corners + sides], dim=1)
        objects = [(1 + k % 3, tuple((torch.rand(2, generator=generator) * 240).tolist()))
                   for k in range(1 + trial % 6)]  # fmt: skip
        known = [(c, (x, y, x + 30 + 10 * k, y + 40)) for k, (c, (x, y)) in enumerate(objects)]
        new_content = [(0.0, 0.0, 320.0, 32.0)] if trial % 2 else []
        prior = prior_targets(known, new_content)
        config = RoIPruningConfig(known_top_k=3 + trial % 4, unknown_top_k=10 + trial)
        assert prune_proposals(proposals, prior, config).tolist() == _prune_region_by_region(
            proposals, prior, config
        ), trial


def test_heads_prune_by_priors(models, images) -> None:
    vanilla, _ = models
    pruning_only = accelerate(vanilla, AccelerationConfig(anchors=False))
    prior = prior_targets([(1, (20.0, 20.0, 60.0, 80.0))])
    _, stock = timed(vanilla, images[:1])
    _, pruned = timed(pruning_only, images[:1], [prior])
    assert 0 < pruned.rois < stock.rois
    assert pruned.rpn_cells == pruned.rpn_cells_total  # the stock RPN


def test_priors_all_past_the_image_edge_search_the_whole_frame(models, images) -> None:
    """A tracked object that left the view: its prior lies past the image, no window is left,
    and the RPN searches the whole image as without priors (not an empty-window crash)."""
    _, accelerated = models
    beyond = [
        prior_targets([(1, (10.0, H + 20.0, 40.0, H + 50.0))], [(W + 20.0, 0.0, W + 30.0, 9.0)])
    ]
    outputs, stats = timed(accelerated, images[:1], beyond)
    got = outputs[0]
    assert stats.rpn_cells == stats.rpn_cells_total  # the stock RPN ran on every cell
    n = got["boxes"].shape[0]
    assert n > 0 and got["masks"].shape == (n, 1, H, W)
