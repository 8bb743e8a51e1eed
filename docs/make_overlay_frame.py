"""Draw docs/overlay.jpg, the README's overlay frame, with the device's own overlay code.

    python docs/make_overlay_frame.py docs/overlay.jpg

The `edgeis` tracker on `synthetic:medium:seed=5`, given the ground truth as the edge result
every 10 frames (the `edgeis transfer-eval` setting, so the picture does not depend on how fast
the host is), drawn at frame 47: 7 frames after the last result.
"""

from __future__ import annotations

import sys

import cv2

from edgeis.client.overlay import Hud, draw_overlay
from edgeis.client.trackers import build_tracker
from edgeis.datasets import open_source
from edgeis.evaluation.transfer_eval import edge_masks

SOURCE, FRAME, INTERVAL = "synthetic:medium:seed=5", 47, 10


def main(out: str) -> int:
    source = open_source(SOURCE)
    tracker = build_tracker("edgeis", intrinsics=source.intrinsics)
    for index in range(FRAME + 1):
        frame = source.frame(index)
        shown = tracker.predict(index, frame.image)
        if index % INTERVAL == 0:
            tracker.update(index, frame.image, edge_masks(frame.truth, index))
    age_ms = max(FRAME - m.source_frame for m in shown) * 1000 / source.fps
    hud = Hud(frame=FRAME, fps=source.fps, mask_age_ms=age_ms, link="")
    image = draw_overlay(frame.image, shown, source.class_names, hud)
    if not cv2.imwrite(out, image, [cv2.IMWRITE_JPEG_QUALITY, 82]):
        raise OSError(f"cannot write {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1] if len(sys.argv) > 1 else "docs/overlay.jpg"))
