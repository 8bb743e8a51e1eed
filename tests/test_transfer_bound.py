"""The transfer bound: each object restricted to the pixels the edge frame saw of it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from edgeis.datasets import Frame, SyntheticSource
from edgeis.evaluation.transfer_bound import SeenAnyBound, SeenBound, TruthLabelled
from edgeis.evaluation.transfer_eval import edge_masks


class EditedSource:
    """``source`` with frame ``index``'s ground truth replaced by ``edit(truth)``."""

    def __init__(self, source: SyntheticSource, index: int, edit) -> None:
        self.source, self.index, self.edit = source, index, edit
        self.intrinsics, self.ref = source.intrinsics, source.ref

    def frame(self, index: int) -> Frame:
        frame = self.source.frame(index)
        if index != self.index:
            return frame
        return dataclasses.replace(frame, truth=self.edit(frame.truth))


@pytest.fixture(scope="module")
def scene() -> SyntheticSource:
    return SyntheticSource("medium", seed=0, motion="medium", frames=12)


def test_on_the_edge_frame_the_bound_is_the_truth(scene: SyntheticSource) -> None:
    truth = scene.frame(0).truth
    bound = SeenBound(scene)
    bound.update(0, scene.frame(0).image, edge_masks(truth, 0))
    shown = bound.predict(0, scene.frame(0).image)
    assert shown and all(np.array_equal(m.mask, truth.mask(m.instance_id)) for m in shown)


def test_later_masks_are_the_seen_part_of_the_truth(scene: SyntheticSource) -> None:
    bound = SeenBound(scene)
    key = scene.frame(0).truth
    bound.update(0, scene.frame(0).image, edge_masks(key, 0))
    now = scene.frame(9).truth
    shares = []
    for m in bound.predict(9, scene.frame(9).image):
        truth = now.mask(m.instance_id)
        assert not (m.mask & ~truth).any()  # never more than the object
        if truth.sum() > 500:
            shares.append(m.mask.sum() / truth.sum())
    # The camera moves: most of each object was seen, not all of every one.
    assert shares and np.median(shares) > 0.8 and min(shares) < 0.999


def test_what_the_edge_frame_did_not_see_is_left_out(scene: SyntheticSource) -> None:
    truth = scene.frame(0).truth
    target = max(truth.visible_ids(), key=lambda k: truth.mask(k).sum())
    _, xs = np.nonzero(truth.mask(target))
    middle = int(np.median(xs))
    hidden = truth.mask(target) & (np.arange(truth.shape[1])[None, :] < middle)

    def hide(t):
        labels = t.instance_map.copy()
        labels[hidden] = 0  # as if another surface covered the object's left part
        return dataclasses.replace(t, instance_map=labels)

    edited = EditedSource(scene, 0, hide)
    bound = SeenBound(edited)
    bound.update(0, scene.frame(0).image, edge_masks(truth, 0))
    shown = {m.instance_id: m.mask for m in bound.predict(1, scene.frame(1).image)}
    now = scene.frame(1).truth.mask(target)
    seen = shown[target]
    assert seen.sum() < 0.7 * now.sum()
    # What is kept lies right of the hidden part (the camera moves a few pixels a frame).
    assert np.nonzero(seen)[1].min() >= middle - 20


def test_sources_without_depth_are_refused(scene: SyntheticSource) -> None:
    flat = EditedSource(scene, 0, lambda t: dataclasses.replace(t, depth=None))
    bound = SeenBound(flat)
    with pytest.raises(ValueError, match="needs ground-truth depth"):
        bound.update(0, scene.frame(0).image, [])
    with pytest.raises(ValueError, match="needs ground-truth depth"):
        TruthLabelled(SeenBound(flat))  # behind a device: refused before the run


def test_the_all_frames_bound_keeps_what_an_earlier_edge_frame_saw(
    scene: SyntheticSource,
) -> None:
    # Frame 5's edge frame sees only the right half of the largest object; frame 0 saw all of it.
    truth = scene.frame(5).truth
    target = max(truth.visible_ids(), key=lambda k: truth.mask(k).sum())
    _, xs = np.nonzero(truth.mask(target))
    hidden = truth.mask(target) & (np.arange(truth.shape[1])[None, :] < int(np.median(xs)))

    def hide(t):
        labels = t.instance_map.copy()
        labels[hidden] = 0
        return dataclasses.replace(t, instance_map=labels)

    edited = EditedSource(scene, 5, hide)
    latest, every = SeenBound(edited), SeenAnyBound(edited)
    for index in (0, 5):
        masks = edge_masks(edited.frame(index).truth, index)
        latest.update(index, scene.frame(index).image, masks)
        every.update(index, scene.frame(index).image, masks)
    now = scene.frame(6).truth
    one = {m.instance_id: m.mask for m in latest.predict(6, scene.frame(6).image)}
    all_ = {m.instance_id: m for m in every.predict(6, scene.frame(6).image)}
    assert set(one) <= set(all_)
    for instance_id, mask in one.items():
        assert not (mask & ~all_[instance_id].mask).any()  # a superset of the latest bound
        assert not (all_[instance_id].mask & ~now.mask(instance_id)).any()  # never more
    assert all_[target].mask.sum() > 1.5 * one[target].sum()
    assert all_[target].source_frame == 5 and all_[target].method == "bound-all"


def test_truth_labelled_names_each_mask_after_the_instance_it_covers(
    scene: SyntheticSource,
) -> None:
    """A device hands the bound its own instance ids (and a stray mask over background): it
    shows exactly what the bound fed the ground-truth ids shows; the stray mask is dropped."""
    truth = scene.frame(0).truth
    masks = edge_masks(truth, 0)
    device_ids = [dataclasses.replace(m, instance_id=100 + m.instance_id) for m in masks]
    stray = dataclasses.replace(device_ids[0], instance_id=999, mask=truth.instance_map == 0)
    labelled = TruthLabelled(SeenBound(scene))
    labelled.update(0, scene.frame(0).image, [*device_ids, stray])
    reference = SeenBound(scene)
    reference.update(0, scene.frame(0).image, masks)
    shown = labelled.predict(3, scene.frame(3).image)
    expected = reference.predict(3, scene.frame(3).image)
    assert len(shown) >= 3
    assert [m.instance_id for m in shown] == [m.instance_id for m in expected]
    assert all(np.array_equal(a.mask, b.mask) for a, b in zip(shown, expected, strict=True))
