"""Progressive JPEGs with many scans, built from a real encoder's output (``tests.hostile_jpeg``).

OpenCV writes a progressive JPEG with libjpeg's 10-scan script. Repeating one of its AC scans
(a few bytes each for a flat image: one end-of-band run) gives a file whose header truthfully
says its size but whose decoder makes one pass over every block per scan: thousands of scans in a
few tens of KB. libjpeg only warns ("inconsistent progression sequence") and decodes it.
"""

from __future__ import annotations

import re
import struct

import cv2
import numpy as np

_NEXT_MARKER = re.compile(rb"\xff[^\x00\xd0-\xd7\xff]")


def segments(data: bytes) -> list[tuple[int, int, int]]:
    """(marker, start, end) of each segment after SOI; a scan's end includes its entropy data."""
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
    """A flat-ish progressive JPEG (libjpeg's script: 10 scans)."""
    image = np.full((height, width, 3), 128, np.uint8)
    image[::2] += 3
    params = [cv2.IMWRITE_JPEG_PROGRESSIVE, 1, cv2.IMWRITE_JPEG_QUALITY, 90]
    ok, buffer = cv2.imencode(".jpg", image, params)
    assert ok
    return buffer.tobytes()


def scan_count(data: bytes) -> int:
    return sum(1 for marker, _, _ in segments(data) if marker == 0xDA)


def many_scans(extra_scans: int, width: int = 640, height: int = 480) -> bytes:
    """A progressive JPEG with ``extra_scans`` copies of its smallest AC scan after the original."""
    data = progressive_jpeg(width, height)
    scans = [(start, end) for marker, start, end in segments(data) if marker == 0xDA]
    start, end = min(scans[1:], key=lambda span: span[1] - span[0])  # an AC scan, not the DC one
    return data[:end] + data[start:end] * extra_scans + data[end:]
