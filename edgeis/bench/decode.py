"""Benchmark: what progressive JPEGs of many scans cost a decoder, and what refusing them costs.

Progressive JPEGs are built from OpenCV's own output: repeating one of its AC scans (a few bytes
for a flat image) gives a file whose header truthfully says its size while its decoder makes one
pass over every block per scan. Measured, interleaved round by round (medians): OpenCV's decode
of a normal camera frame (a synthetic scene, JPEG q90), of progressive files of 10 (libjpeg's
script), ``MAX_JPEG_SCANS`` and more scans, and ``check_image_header`` on a file of ~600,000
scans (what the server runs instead of decoding it). Prints the ratios to the normal decode and
writes them as JSON.

    python -m edgeis.bench.decode [--rounds 5] [--json decode.json]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import platform
import re
import struct
import time
from pathlib import Path

import cv2
import numpy as np

from edgeis.datasets import open_source
from edgeis.encoding.still import StillEncoder
from edgeis.protocol import ImagePayload
from edgeis.server.imageguard import MAX_JPEG_SCANS, ImageHeaderError, check_image_header

_NEXT_MARKER = re.compile(rb"\xff[^\x00\xd0-\xd7\xff]")
HOSTILE_SCANS = 600_000  # ~7 MB: within the default max_request_bytes


def segments(data: bytes) -> list[tuple[int, int, int]]:
    """(marker, start, end) of each JPEG segment after SOI; a scan's end includes its data."""
    pos, out = 2, []
    while pos < len(data):
        marker = data[pos + 1]
        if marker == 0xD9:
            out.append((marker, pos, pos + 2))
            break
        (length,) = struct.unpack_from(">H", data, pos + 2)
        end = pos + 2 + length
        if marker == 0xDA:
            found = _NEXT_MARKER.search(data, end)
            end = found.start() if found is not None else len(data)
        out.append((marker, pos, end))
        pos = end
    return out


def progressive_jpeg(width: int = 640, height: int = 480) -> bytes:
    """A flat-ish progressive JPEG from OpenCV (libjpeg's script: 10 scans)."""
    image = np.full((height, width, 3), 128, np.uint8)
    image[::2] += 3
    params = [cv2.IMWRITE_JPEG_PROGRESSIVE, 1, cv2.IMWRITE_JPEG_QUALITY, 90]
    ok, buffer = cv2.imencode(".jpg", image, params)
    if not ok:
        raise RuntimeError("OpenCV could not write a progressive JPEG")
    return buffer.tobytes()


def scan_count(data: bytes) -> int:
    """Scans (SOS segments) in a JPEG."""
    return sum(1 for marker, _, _ in segments(data) if marker == 0xDA)


def many_scans(extra_scans: int, width: int = 640, height: int = 480) -> bytes:
    """A progressive JPEG with ``extra_scans`` copies of its smallest AC scan after it."""
    data = progressive_jpeg(width, height)
    scans = [(start, end) for marker, start, end in segments(data) if marker == 0xDA]
    start, end = min(scans[1:], key=lambda span: span[1] - span[0])  # an AC scan, not the DC one
    return data[:end] + data[start:end] * extra_scans + data[end:]


def _decode_ms(data: bytes) -> float:
    buffer = np.frombuffer(data, np.uint8)
    started = time.perf_counter()
    cv2.imdecode(buffer, cv2.IMREAD_COLOR)
    return (time.perf_counter() - started) * 1e3


def _guard_ms(data: bytes) -> float:
    payload = ImagePayload(codec="jpeg", width=640, height=480, data=data)
    started = time.perf_counter()
    with contextlib.suppress(ImageHeaderError):  # ImageTooCostly: the server's answer
        check_image_header(payload)
    return (time.perf_counter() - started) * 1e3


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--json", type=Path, help="write the results here")
    args = parser.parse_args(argv)
    frame = open_source("synthetic:medium:frames=2").frame(1).image
    normal = StillEncoder(codec="jpeg", quality=90).encode(frame).data
    decoded = {
        "normal frame (synthetic, q90)": normal,
        "progressive, 10 scans": progressive_jpeg(),
        f"progressive, {MAX_JPEG_SCANS} scans": many_scans(MAX_JPEG_SCANS - 10),
        "progressive, 3010 scans": many_scans(3000),
        "progressive, 30010 scans": many_scans(30_000),
    }
    hostile = many_scans(HOSTILE_SCANS)
    times: dict[str, list[float]] = {name: [] for name in decoded}
    guard: list[float] = []
    for _ in range(args.rounds):
        for name, data in decoded.items():
            times[name].append(_decode_ms(data))
        guard.append(_guard_ms(hostile))
    medians = {name: float(np.median(ms)) for name, ms in times.items()}
    reference = medians["normal frame (synthetic, q90)"]
    rows = [
        {"case": name, "bytes": len(decoded[name]), "scans": scan_count(decoded[name]),
         "decode_ms": ms, "x_normal": ms / reference}
        for name, ms in medians.items()
    ]  # fmt: skip
    guard_ms = float(np.median(guard))
    for row in rows:
        print(f"{row['case']:32s} {row['bytes']:>9d} B {row['scans']:>6d} scans "
              f"{row['decode_ms']:9.2f} ms  {row['x_normal']:7.2f} x normal")  # fmt: skip
    print(f"check_image_header, {HOSTILE_SCANS + 10} scans ({len(hostile)} B): "
          f"{guard_ms:.3f} ms ({guard_ms / reference:.3f} x normal), refused")  # fmt: skip
    if args.json is not None:
        result = {
            "cpu": platform.processor() or platform.machine(),
            "rounds": args.rounds,
            "decodes": rows,
            "guard": {"scans": HOSTILE_SCANS + 10, "bytes": len(hostile), "ms": guard_ms},
        }
        args.json.write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
