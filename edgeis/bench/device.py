"""Benchmark: the device's per-frame steps on one synthetic scene, median ms.

    python -m edgeis.bench.device [--source synthetic:medium:seed=0] [--frames 60]

``process`` is camera (rendering) + tracking + keyframe signals (the device pipeline's first
step, with scoring attached as the live device has it); ``encode`` is region partition +
encoding + priors for a frame whose shown masks are the ground truth.
"""

from __future__ import annotations

import argparse
import dataclasses

from edgeis.bench.timing import median_ms
from edgeis.client.config import ClientConfig
from edgeis.client.device import DeviceClient
from edgeis.client.interfaces import TrackedMask, TransferMethod


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--source", default="synthetic:medium:seed=0")
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--codec", default=None, help="device codec (default: the config's)")
    args = parser.parse_args()
    config = ClientConfig(client_id="bench", source=args.source)
    if args.codec:
        config = dataclasses.replace(config, codec=args.codec)
    device = DeviceClient(config)
    pipeline, source = device.pipeline, device.source
    indices = iter(range(10**9))
    process_ms = median_ms(lambda: pipeline.process(source.frame(next(indices))), args.frames)
    captured = pipeline.process(source.frame(args.frames))
    truth = captured.frame.truth
    assert truth is not None, "the benchmark needs a source with ground truth"
    shown = [
        TrackedMask(instance_id=i, class_id=c, score=1.0, mask=truth.mask(i),
                    source_frame=captured.frame.index, method=TransferMethod.TRUTH)
        for i, c in truth.classes.items() if truth.mask(i).any()
    ]  # fmt: skip
    captured = dataclasses.replace(captured, shown=shown)

    def encode() -> int:
        return len(pipeline.encode(captured, capture_time_s=0.0, now_s=0.0).request.image.data)

    prepare_ms = median_ms(encode, args.frames)
    size = encode()
    print(f"source {args.source}, {len(shown)} objects, codec {config.codec}")
    print(f"process         {process_ms:7.2f} ms median over {args.frames}")
    print(f"encode          {prepare_ms:7.2f} ms median over {args.frames} ({size} bytes)")


if __name__ == "__main__":
    main()
