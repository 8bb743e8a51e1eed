"""Frame encoding (paper V): region partition, the codecs on the wire, reply and prior sizes.

Modules: ``partition`` (tiles classed as background / static object / dynamic object / new
content), ``config`` (quality per level, the ``[encoding]`` table), ``atlas`` (tiles packed into
compact images), ``tiled`` (``jpeg-tiles`` / ``webp-tiles``), ``hevc`` (libx265 intra frames,
uniform or with per-region QP offsets), ``still`` (whole-frame ``jpeg`` / ``png`` / ``webp``),
``encoders`` (encoders by name, for the device), ``decoders`` (decoders by name, for the
server), ``errors`` (``CodecError``), ``replies`` (reply and prior sizes). Its benchmark,
``edgeis bench encode``, is ``edgeis.bench.encode``.
"""
