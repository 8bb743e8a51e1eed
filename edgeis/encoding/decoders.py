"""Frame decoding by codec name: what the server runs on an ``ImagePayload``.

Codec names travel in ``ImagePayload.codec``. Registered here: the whole-frame codecs of
``still`` (``jpeg``, ``png``, ``webp``), the tile atlases of ``tiled`` (``jpeg-tiles``,
``webp-tiles``), and ``hevc`` / ``hevc-roi`` where PyAV is installed; ``register_decoder`` adds
others. Kept apart from the encoders so the server decodes without importing them.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable

import numpy as np

from edgeis.encoding.errors import CodecError
from edgeis.encoding.still import STILL_CODECS, decode_still
from edgeis.encoding.tiled import TILED_CODECS, decode_tiled
from edgeis.protocol import ImagePayload
from edgeis.protocol.fields import TOKEN_RE, TOKEN_RULE

Decoder = Callable[[ImagePayload], np.ndarray]


def _builtin_decoders() -> dict[str, Decoder]:
    decoders: dict[str, Decoder] = {
        **dict.fromkeys(STILL_CODECS, decode_still),
        **dict.fromkeys(TILED_CODECS, decode_tiled),
    }
    if importlib.util.find_spec("av") is not None:
        from edgeis.encoding.hevc import HEVC_CODECS, decode_hevc

        decoders.update(dict.fromkeys(HEVC_CODECS, decode_hevc))
    return decoders


_DECODERS: dict[str, Decoder] = _builtin_decoders()


def register_decoder(name: str, decoder: Decoder) -> None:
    """Let ``decode_image`` decode payloads whose codec is ``name`` with ``decoder`` (which
    returns an (H, W, 3) uint8 BGR image or raises CodecError); replaces an earlier one."""
    if TOKEN_RE.fullmatch(name) is None:
        raise ValueError(f"codec name {name!r} is not a valid name ({TOKEN_RULE})")
    _DECODERS[name] = decoder


def decodable_codecs() -> tuple[str, ...]:
    """Names of the codecs ``decode_image`` accepts."""
    return tuple(sorted(_DECODERS))


def decode_image(payload: ImagePayload) -> np.ndarray:
    """(H, W, 3) uint8 BGR image of ``payload``; CodecError when it cannot be decoded or its
    size differs from the declared width x height."""
    decoder = _DECODERS.get(payload.codec)
    if decoder is None:
        raise CodecError(
            f"unknown codec {payload.codec!r}; this server decodes {decodable_codecs()}"
        )
    image = decoder(payload)
    height, width = image.shape[:2]
    if (width, height) != (payload.width, payload.height):
        raise CodecError(
            f"decoded image is {width}x{height} but the payload declares "
            f"{payload.width}x{payload.height}"
        )
    return image
