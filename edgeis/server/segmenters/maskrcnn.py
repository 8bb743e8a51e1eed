"""Mask R-CNN (torchvision) as a segmenter: weights from a file, one forward pass per batch.

Checkpoints are read from a path the user gives (nothing is downloaded):

* torchvision's published COCO checkpoint for ``resnet50-fpn`` (a bare state dict, e.g.
  ``maskrcnn_resnet50_fpn_coco-bf2d0c1e.pth``), with torchvision's COCO class names;
* an edgeIS checkpoint: a dict ``{"format": CHECKPOINT_FORMAT, "arch": str, "class_names":
  [...], "min_size": int, "max_size": int, "state_dict": {...}}``.

A checkpoint that does not fit the architecture raises ``CheckpointMismatch`` naming the
missing, unexpected or mis-shaped parameters.
"""

from __future__ import annotations

import pickle
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.fx.experimental.optimization import fuse
from torchvision.models.detection import MaskRCNN_ResNet50_FPN_Weights, maskrcnn_resnet50_fpn

from edgeis.server.models.accelerated import accelerate
from edgeis.server.models.inputs import image_tensor
from edgeis.server.models.outputs import drop_scores_below, threshold_output
from edgeis.server.models.priors import Priors, border_boxes, prior_targets
from edgeis.server.models.settings import MaskRCNNConfig
from edgeis.server.segmenters.base import Detection, SegmentationTask

CHECKPOINT_FORMAT = "edgeis-maskrcnn/1"
ARCHITECTURES = ("resnet50-fpn", "compact-fpn")
DEFAULT_WEIGHTS_NAME = "compact-fpn.pt"


_UNREADABLE = (pickle.UnpicklingError, RuntimeError, EOFError, KeyError, IndexError, ValueError,
               TypeError, AttributeError, UnicodeDecodeError)  # fmt: skip


class CheckpointMismatch(ValueError):
    """A checkpoint's parameters do not fit the requested architecture."""


def build_maskrcnn(arch: str, num_classes: int, *, min_size: int, max_size: int) -> torch.nn.Module:
    """An untrained torchvision Mask R-CNN of ``arch``, ``num_classes`` counting the background."""
    if arch not in ARCHITECTURES:
        raise ValueError(f"unknown Mask R-CNN architecture {arch!r}; known: {ARCHITECTURES}")
    if arch == "compact-fpn":
        from edgeis.server.models.compact import build_compact_maskrcnn

        return build_compact_maskrcnn(num_classes, min_size=min_size, max_size=max_size)
    return maskrcnn_resnet50_fpn(
        weights=None,
        weights_backbone=None,
        num_classes=num_classes,
        min_size=min_size,
        max_size=max_size,
    )


def default_weights_path() -> Path:
    """Where the bundled compact model's weights live (package data; may not exist yet)."""
    return Path(__file__).resolve().parents[1] / "weights" / DEFAULT_WEIGHTS_NAME


@dataclass(frozen=True)
class Checkpoint:
    """A checkpoint read from disk: architecture, class names, resize sizes (px), weights."""

    arch: str
    class_names: tuple[str, ...]
    min_size: int
    max_size: int
    state_dict: dict[str, Any]


def read_checkpoint(path: Path, arch: str | None) -> Checkpoint:
    """Read ``path``; ``arch`` None accepts the architecture the checkpoint names."""
    if not path.is_file():
        raise FileNotFoundError(f"Mask R-CNN weights not found: {path}")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except _UNREADABLE as error:  # not a torch.save file: torch's reader fails in many ways
        raise CheckpointMismatch(
            f"{path} is not a readable torch checkpoint (corrupt, truncated or another format:"
            f" {type(error).__name__})"
        ) from error
    if isinstance(blob, dict) and blob.get("format") == CHECKPOINT_FORMAT:
        if arch is not None and blob["arch"] != arch:
            raise CheckpointMismatch(f"{path} holds a {blob['arch']!r} model, not {arch!r}")
        return Checkpoint(
            blob["arch"],
            tuple(blob["class_names"]),
            blob["min_size"],
            blob["max_size"],
            blob["state_dict"],
        )
    if isinstance(blob, dict) and all(isinstance(v, torch.Tensor) for v in blob.values()):
        categories = tuple(MaskRCNN_ResNet50_FPN_Weights.COCO_V1.meta["categories"])
        return Checkpoint(arch or "resnet50-fpn", categories, 800, 1333, blob)
    raise CheckpointMismatch(f"{path} is neither a torchvision state dict nor an edgeIS checkpoint")


def load_state(model: torch.nn.Module, state: dict[str, Any], origin: str) -> None:
    """Load ``state`` strictly; on mismatch raise CheckpointMismatch listing what differs."""
    own = model.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    shapes = [
        f"{k}: checkpoint {tuple(state[k].shape)} vs model {tuple(own[k].shape)}"
        for k in sorted(set(own) & set(state))
        if state[k].shape != own[k].shape
    ]
    if missing or unexpected or shapes:
        parts = []
        if missing:
            parts.append(f"missing {len(missing)} (e.g. {missing[:3]})")
        if unexpected:
            parts.append(f"unexpected {len(unexpected)} (e.g. {unexpected[:3]})")
        if shapes:
            parts.append(f"mis-shaped {len(shapes)} (e.g. {shapes[:3]})")
        raise CheckpointMismatch(f"checkpoint {origin} does not fit the model: " + "; ".join(parts))
    model.load_state_dict(state)


def serving_layout(
    model: torch.nn.Module,
    device: torch.device,
    *,
    backbone_bf16: bool = False,
    fold_batch_norms: bool = True,
) -> torch.nn.Module:
    """``model`` (a torchvision Mask R-CNN in eval mode) with its trunk's batch norms folded
    into the convolutions before them (``fold_batch_norms``, ``torch.fx`` ``fuse``; float32
    detections equal to rounding); on the CPU, its backbone's weights in
    channels-last memory and its feature maps handed on in the stock (contiguous) layout; with
    ``backbone_bf16``, on any device, the backbone's weights in bfloat16, its input cast to
    bfloat16 and its maps handed on in the model's own dtype, so that the RPN, the RoI heads and
    the boxes keep full precision.

    The compact model's convolutions run faster channels-last on a CPU, but RoIAlign and the
    mask head's convolutions run slower on such maps, so the maps are copied back (under
    1 MB); on CUDA the stock layout is kept. Where the hardware has no bfloat16 arithmetic (no
    AMX or AVX512-BF16) bfloat16 is converted in software and expected to be slower, so the
    bfloat16 backbone is off unless asked for: time it with ``python -m
    edgeis.bench.layout`` on the edge box first (measurements: docs/design-notes.md).
    """
    if model.training:
        raise ValueError("serving_layout folds batch norms into convolutions: give an eval model")
    backbone = model.backbone
    assert isinstance(backbone, torch.nn.Module)
    dtype = next(backbone.parameters()).dtype
    if fold_batch_norms:
        backbone.body = fuse(backbone.body)
    if device.type == "cpu":
        backbone.to(memory_format=torch.channels_last)
    if backbone_bf16:
        backbone.to(torch.bfloat16)
        backbone.register_forward_pre_hook(_bfloat16_input)
    if device.type == "cpu" or backbone_bf16:
        backbone.register_forward_hook(_MapsAs(dtype))
    return model


def _bfloat16_input(module: torch.nn.Module, inputs: tuple[torch.Tensor]) -> tuple[torch.Tensor]:
    """Forward pre-hook: the (B, 3, H, W) image batch in bfloat16."""
    return (inputs[0].to(torch.bfloat16),)


class _MapsAs:
    """Forward hook: the backbone's feature maps in the stock memory layout and ``dtype``."""

    def __init__(self, dtype: torch.dtype) -> None:
        self.dtype = dtype

    def __call__(
        self, module: torch.nn.Module, inputs: object, maps: dict[str, torch.Tensor]
    ) -> OrderedDict[str, torch.Tensor]:
        return OrderedDict(
            (name, m.to(self.dtype, memory_format=torch.contiguous_format))
            for name, m in maps.items()
        )


class MaskRCNNSegmenter:
    """torchvision Mask R-CNN inference over a batch of BGR frames."""

    name = "maskrcnn"

    def __init__(self, config: MaskRCNNConfig) -> None:
        weights = config.weights if config.weights is not None else default_weights_path()
        checkpoint = read_checkpoint(weights, config.arch)
        self.class_names = checkpoint.class_names
        self.arch = checkpoint.arch
        self._config = config
        self.input_sides = (
            config.min_size or checkpoint.min_size,
            config.max_size or checkpoint.max_size,
        )
        model = build_maskrcnn(
            checkpoint.arch,
            len(checkpoint.class_names),
            min_size=self.input_sides[0],
            max_size=self.input_sides[1],
        )
        load_state(model, checkpoint.state_dict, str(weights))
        self._device = torch.device(config.device)
        self._dtype = (
            torch.float16 if config.half and self._device.type == "cuda" else torch.float32
        )
        if config.accelerate:
            model = accelerate(model, config.acceleration)
        self._model = serving_layout(
            model.to(self._device, self._dtype).eval(),
            self._device,
            backbone_bf16=config.backbone_bf16,
        )
        drop_scores_below(self._model, config.score_threshold)  # the same detections, sooner
        # While raw_outputs sets _paste_sizes, the transform draws the detections at those
        # sizes: torchvision scales the boxes from its input to them and pastes each mask there
        # from the mask head's 28 x 28, so a frame sent at the model's input size is answered
        # at the captured size as precisely as the captured frame would be.
        self._paste_sizes: list[tuple[int, int]] | None = None
        stock_postprocess = self._model.transform.postprocess

        def postprocess(result, image_shapes, original_image_sizes):
            sizes = original_image_sizes if self._paste_sizes is None else self._paste_sizes
            return stock_postprocess(result, image_shapes, sizes)

        self._model.transform.postprocess = postprocess

    @property
    def backbone_bf16(self) -> bool:
        """Whether the backbone runs in bfloat16 (as configured, or chosen for the hardware)."""
        return bool(self._config.backbone_bf16)

    @property
    def model(self) -> torch.nn.Module:
        """The torchvision model the segmenter runs (eval mode, on its device)."""
        return self._model

    def segment(self, tasks: Sequence[SegmentationTask]) -> list[list[Detection]]:
        priors = [self.priors(task) for task in tasks] if self._config.accelerate else None
        outputs = self.raw_outputs(
            [task.image for task in tasks], priors, [task.mask_shape for task in tasks]
        )
        return [self._detections(output) for output in outputs]

    def priors(self, task: SegmentationTask) -> Priors:
        """The model's priors for ``task``: its transferred objects' classes and boxes and its
        new-content boxes, with the frame's border strips (``border_boxes``) when it names any
        region, on the model's device (no boxes: the whole frame is searched)."""
        new_content = list(task.new_content_boxes)
        if task.priors or new_content:
            h, w = task.image.shape[:2]
            new_content += border_boxes(w, h, self._config.acceleration.border_share)
        return prior_targets([(p.class_id, p.box) for p in task.priors], new_content, self._device)

    @torch.inference_mode()
    def raw_outputs(
        self,
        images: Sequence[np.ndarray],
        priors: Sequence[Priors] | None = None,
        mask_shapes: Sequence[tuple[int, int]] | None = None,
    ) -> list[dict[str, torch.Tensor]]:
        """torchvision's output dicts for (H, W, 3) uint8 BGR ``images``: every detection the
        model keeps (those scoring at least the configured threshold: ``drop_scores_below``),
        before the mask threshold (``priors``: one dict per image, used by the accelerated model
        only), boxes and masks at ``mask_shapes`` (H, W) when given, else at each image's size."""
        tensors = [image_tensor(image, self._device, self._dtype) for image in images]
        self._paste_sizes = None if mask_shapes is None else list(mask_shapes)
        try:
            if self._config.accelerate and priors is not None:
                return self._model(tensors, list(priors))
            return self._model(tensors)
        finally:
            self._paste_sizes = None

    def _detections(self, output: dict[str, torch.Tensor]) -> list[Detection]:
        kept = threshold_output(
            output,
            score_threshold=self._config.score_threshold,
            mask_threshold=self._config.mask_threshold,
        )
        return [
            Detection(class_id=int(label), score=float(score), mask=mask)
            for label, score, mask in zip(kept.labels, kept.scores, kept.masks, strict=True)
        ]
