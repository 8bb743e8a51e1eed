"""The one error of frame codecs."""

from __future__ import annotations


class CodecError(ValueError):
    """An image could not be encoded or decoded; the message says why."""
