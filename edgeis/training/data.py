"""Training samples: synthetic frames as torchvision detection targets, with light augmentation.

A sample is a pure function of ``(seed, step)``: resuming at step k replays exactly the batches an
uninterrupted run would have seen. Scenes are drawn from a window of ``scenes_per_window`` specs
that changes every ``window_steps`` steps, so generating scenes (about 0.3 s each) stays a small
share of a step.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import cv2
import numpy as np
import torch

from edgeis.datasets import FrameSource, GroundTruth, open_source
from edgeis.scoring import DEFAULT_MIN_VISIBLE_PX
from edgeis.server.models.inputs import image_tensor
from edgeis.training.split import FRAMES_PER_SEQUENCE, train_spec

MIN_INSTANCE_PX = DEFAULT_MIN_VISIBLE_PX  # the smallest instance the scoring scores


@dataclass(frozen=True, kw_only=True)
class DataConfig:
    """batch: frames per step. window_steps / scenes_per_window: see the module docstring.
    flip: probability of a horizontal flip. jpeg: probability of a JPEG round trip at a quality
    drawn from jpeg_quality (the server sees decoded, compressed frames). jitter: max relative
    brightness / contrast change."""

    batch: int = 4
    window_steps: int = 50
    scenes_per_window: int = 12
    flip: float = 0.5
    jpeg: float = 0.5
    jpeg_quality: tuple[int, int] = (35, 95)
    jitter: float = 0.15


def targets_from_truth(
    truth: GroundTruth, min_px: int = MIN_INSTANCE_PX
) -> dict[str, torch.Tensor]:
    """Ground truth -> {"boxes": (N, 4) float32 x0 y0 x1 y1 px, "labels": (N,) int64,
    "masks": (N, H, W) uint8} over the instances with at least ``min_px`` pixels."""
    imap = truth.instance_map
    counts = np.bincount(imap.ravel())
    ids = [k for k in np.nonzero(counts >= min_px)[0] if k > 0 and truth.classes.get(int(k), 0) > 0]
    h, w = imap.shape
    masks = np.zeros((len(ids), h, w), np.uint8)
    boxes = np.zeros((len(ids), 4), np.float32)
    for row, k in enumerate(ids):
        mask = imap == k
        ys, xs = np.nonzero(mask)
        masks[row] = mask
        boxes[row] = (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1)
    labels = [truth.classes[int(k)] for k in ids]
    return {
        "boxes": torch.from_numpy(boxes),
        "labels": torch.tensor(labels, dtype=torch.int64),
        "masks": torch.from_numpy(masks),
    }


def augment(
    image: np.ndarray, imap: np.ndarray, rng: np.random.Generator, config: DataConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Flip, JPEG round trip and brightness/contrast jitter; returns new (image, instance map)."""
    if rng.random() < config.flip:
        image, imap = image[:, ::-1], imap[:, ::-1]
    if rng.random() < config.jpeg:
        quality = int(rng.integers(config.jpeg_quality[0], config.jpeg_quality[1] + 1))
        ok, encoded = cv2.imencode(
            ".jpg", np.ascontiguousarray(image), [cv2.IMWRITE_JPEG_QUALITY, quality]
        )
        if ok:
            image = cv2.imdecode(encoded, cv2.IMREAD_COLOR)
    if config.jitter > 0:
        gain = 1.0 + rng.uniform(-config.jitter, config.jitter)
        bias = 255.0 * rng.uniform(-config.jitter, config.jitter) / 2
        image = np.clip(image.astype(np.float32) * gain + bias, 0, 255).astype(np.uint8)
    return np.ascontiguousarray(image), np.ascontiguousarray(imap)


class SceneCache:
    """The last ``capacity`` opened frame sources, by spec (least recently used dropped)."""

    def __init__(self, capacity: int = 24) -> None:
        self._sources: OrderedDict[str, FrameSource] = OrderedDict()
        self._capacity = capacity

    def get(self, spec: str) -> FrameSource:
        source = self._sources.pop(spec, None) or open_source(spec)
        self._sources[spec] = source
        while len(self._sources) > self._capacity:
            self._sources.popitem(last=False)
        return source


def training_batch(
    seed: int, step: int, config: DataConfig, cache: SceneCache
) -> tuple[list[torch.Tensor], list[dict[str, torch.Tensor]]]:
    """The batch of step ``step``: ``config.batch`` images (3, 480, 640) float32 and targets."""
    window = np.random.default_rng([seed, 1, step // config.window_steps])
    specs = [train_spec(window) for _ in range(config.scenes_per_window)]
    rng = np.random.default_rng([seed, 2, step])
    images, targets = [], []
    for _ in range(config.batch):
        source = cache.get(specs[int(rng.integers(len(specs)))])
        frame = source.frame(int(rng.integers(min(len(source), FRAMES_PER_SEQUENCE))))
        assert frame.truth is not None, f"{source.ref} has no ground truth"
        image, imap = augment(frame.image, frame.truth.instance_map, rng, config)
        truth = GroundTruth(instance_map=imap, classes=frame.truth.classes)
        images.append(image_tensor(image))
        targets.append(targets_from_truth(truth))
    return images, targets
