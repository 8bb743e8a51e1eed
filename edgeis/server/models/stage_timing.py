"""Stage timing of a torchvision R-CNN by forward hooks, attached from outside the model.

``StageTimer().attach(model)`` hooks the model's backbone, RPN and RoI heads (and the heads' box
RoI pool, to count the RoIs entering the box head); each call of the model then adds its stage
times to ``timer.times`` until ``timer.take()`` hands them over and starts afresh. A model
nobody times carries no hooks and pays nothing. One timer may time several models that share
parts (the variants of one model): a part is hooked once.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import torch
from torch import nn
from torch.utils.hooks import RemovableHandle
from torchvision.models.detection.generalized_rcnn import GeneralizedRCNN
from torchvision.models.detection.image_list import ImageList

from edgeis.server.models.anchor_placement import PriorGuidedRPN


@dataclass
class StageTimes:
    """Accumulated wall time per stage, ms; RoIs that entered the box head; feature-map cells
    the RPN head evaluated, and all cells of the maps it ran on (those of the crop, for an image
    whose backbone was restricted; the stock RPN evaluates every cell)."""

    backbone_ms: float = 0.0
    rpn_ms: float = 0.0
    heads_ms: float = 0.0
    rois: int = 0
    rpn_cells: int = 0
    rpn_cells_total: int = 0


class StageTimer:
    """Adds the stage times of the models it is attached to into ``times``. On CUDA each stage
    waits for the device when it starts and ends (``synchronize``), so a stage is charged its
    own kernels: timed calls lose their overlap of stages."""

    def __init__(self) -> None:
        self.times = StageTimes()
        self._hooked: set[int] = set()
        self._handles: list[RemovableHandle] = []
        self._started: dict[str, float] = {}
        self._cuda = False

    def attach(self, model: GeneralizedRCNN) -> StageTimer:
        """Hook ``model``'s parts (those not hooked yet); returns the timer."""
        for stage, part in (
            ("backbone", model.backbone),
            ("rpn", model.rpn),
            ("heads", model.roi_heads),
        ):
            if id(part) not in self._hooked:
                self._hooked.add(id(part))
                self._handles.append(
                    part.register_forward_pre_hook(self._starter(stage), prepend=True)
                )
                self._handles.append(part.register_forward_hook(self._stopper(stage)))
        pool = model.roi_heads.box_roi_pool
        if id(pool) not in self._hooked:
            self._hooked.add(id(pool))
            self._handles.append(pool.register_forward_pre_hook(self._count_rois))
        return self

    def take(self) -> StageTimes:
        """The times accumulated since the last ``take``; the timer starts afresh."""
        times, self.times = self.times, StageTimes()
        return times

    def detach(self) -> None:
        """Remove every hook the timer placed."""
        for handle in self._handles:
            handle.remove()
        self._handles.clear()
        self._hooked.clear()

    def _now(self) -> float:
        if self._cuda:
            torch.cuda.synchronize()
        return time.perf_counter()

    def _starter(self, stage: str):
        def start(module: nn.Module, args: tuple[Any, ...]) -> None:
            if stage == "backbone":
                self._cuda = args[0].device.type == "cuda"
            self._started[stage] = self._now()

        return start

    def _stopper(self, stage: str):
        def stop(module: nn.Module, args: tuple[Any, ...], output: Any) -> None:
            elapsed = (self._now() - self._started.pop(stage)) * 1000.0
            setattr(self.times, f"{stage}_ms", getattr(self.times, f"{stage}_ms") + elapsed)
            if stage == "rpn":
                self._count_cells(module, *args)

        return stop

    def _count_cells(
        self, rpn: nn.Module, images: ImageList, features: dict[str, torch.Tensor], *rest: Any
    ) -> None:
        total = sum(int(m.shape[-2]) * int(m.shape[-1]) for m in features.values())
        count = len(images.image_sizes)
        self.times.rpn_cells_total += total * count
        if isinstance(rpn, PriorGuidedRPN):
            self.times.rpn_cells += sum(rpn.evaluated_cells(images, features, *rest))
        else:
            self.times.rpn_cells += total * count

    def _count_rois(self, module: nn.Module, args: tuple[Any, ...]) -> None:
        self.times.rois += sum(len(boxes) for boxes in args[1])
