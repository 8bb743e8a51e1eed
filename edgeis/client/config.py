"""Device (client) configuration as data: a TOML file (deploy/client.toml) overridable by flags."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from edgeis.client.keyframes import POLICIES, KeyframeConfig
from edgeis.configfile import load_config
from edgeis.encoding.config import EncodingConfig
from edgeis.protocol import validate_name
from edgeis.protocol.limits import MAX_FPS
from edgeis.server.config import SegmenterConfig, segmenter_config_from_mapping
from edgeis.transport import ZenohSettings

ENCODER_NAMES: tuple[str, ...] = (
    "jpeg", "webp", "png", "jpeg-lowpass", "jpeg-tiles", "webp-tiles", "hevc", "hevc-roi",
)  # fmt: skip
"""``edgeis.encoding.encoders.ENCODERS``, listed here so loading a config imports no codec."""


@dataclass(frozen=True, kw_only=True)
class ClientConfig:
    """One device's settings.

    client_id: name of the device (1..64 of [A-Za-z0-9_.-]). source: frame source spec
    (``synthetic:medium``, ``davis:ROOT:SEQ``, ``folder:DIR``, ``video:PATH``). fps: capture rate
    (None = the source's). server_id: a fixed edge server, or None to pick by liveliness and
    load. request_timeout_s: per-request deadline. warmup_timeout_s: deadline of the first
    request after a Hello to a server (it may still be warming its model up). server_wait_s: how
    long to wait for a server at start. jpeg_quality: 1..100, of the whole-frame still codecs.
    max_in_flight: outstanding requests allowed (K). tracker: mask tracker name. policy: when
    frames are sent ("best-effort": whenever a slot is free; "keyframe": on new content, object
    motion, low transfer confidence or periodic refresh, knobs in ``keyframe``, table
    ``[keyframe]``).
    codec: frame encoder (``edgeis.encoding.encoders``: "jpeg", "jpeg-tiles", "hevc-roi", ...);
    encoding: tiles and per-region qualities (table ``[encoding]``). network: netem profile
    between device and edge ("none" = direct). network_seed: seed of the emulated link.
    video_out / png_dir: overlay outputs. on_device: a segmenter the device runs itself instead
    of offloading (the mobile-only system, ``edgeis.client.on_device``; table ``[on_device]``,
    the server's ``[segmenter]`` keys); None = offload to the edge. preload: read the run's
    frames into memory before its clock starts (``edgeis.datasets.preload``: a camera delivers
    frames for free, and rendering or decoding them would be charged to the device's loop).
    trace: write one JSON line per frame and per edge result here (``edgeis.client.trace``).
    pacing: after each reply, send nothing for this share of the time its request waited in
    the server's queue (0 = off; ``edgeis.client.pipeline``).
    record: write every request sent, with its send time, here (``edgeis.client.recording``:
    a stream ``edgeis loadtest --replay`` plays back).
    """

    client_id: str = "device-0"
    source: str = "synthetic:medium"
    fps: float | None = None
    zenoh: ZenohSettings = field(default_factory=ZenohSettings.for_client)
    server_id: str | None = None
    request_timeout_s: float = 2.0
    warmup_timeout_s: float = 20.0
    server_wait_s: float = 10.0
    jpeg_quality: int = 90
    max_in_flight: int = 1
    tracker: str = "edgeis"
    policy: str = "best-effort"
    keyframe: KeyframeConfig = field(default_factory=KeyframeConfig)
    codec: str = "jpeg-tiles"
    encoding: EncodingConfig = field(default_factory=EncodingConfig)
    network: str = "none"
    network_seed: int = 0
    video_out: Path | None = None
    png_dir: Path | None = None
    on_device: SegmenterConfig | None = None
    preload: bool = False
    trace: Path | None = None
    record: Path | None = None
    pacing: float = 1.0

    def __post_init__(self) -> None:
        validate_name("client_id", self.client_id)
        if self.server_id is not None:
            validate_name("server_id", self.server_id)
        if self.fps is not None and not 0 < self.fps <= MAX_FPS:
            raise ValueError(f"fps must be in (0, {MAX_FPS:g}], got {self.fps}")
        if self.request_timeout_s <= 0 or self.server_wait_s < 0:
            raise ValueError("request_timeout_s must be > 0 and server_wait_s >= 0")
        if not 1 <= self.jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality must be 1..100, got {self.jpeg_quality}")
        if self.pacing < 0:
            raise ValueError(f"pacing must be >= 0, got {self.pacing}")
        if self.max_in_flight < 1:
            raise ValueError(f"max_in_flight must be >= 1, got {self.max_in_flight}")
        if self.policy not in POLICIES:
            raise ValueError(f"unknown policy {self.policy!r}; known: {POLICIES}")
        if self.codec not in ENCODER_NAMES:
            raise ValueError(f"unknown codec {self.codec!r}; known: {ENCODER_NAMES}")


def client_config_from_mapping(data: Mapping[str, Any]) -> ClientConfig:
    """Build a ClientConfig from a parsed TOML document (tables [zenoh] for the session,
    [keyframe] and [encoding] for the policy's and the encoder's knobs)."""
    names = {f.name for f in fields(ClientConfig)}
    unknown = set(data) - names
    if unknown:
        raise ValueError(f"unknown keys in the client config: {sorted(unknown)}")
    values = dict(data)
    if "zenoh" in values:
        values["zenoh"] = ZenohSettings.from_mapping(values["zenoh"])
    if "keyframe" in values:
        values["keyframe"] = KeyframeConfig.from_mapping(values["keyframe"])
    if "encoding" in values:
        values["encoding"] = EncodingConfig.from_mapping(values["encoding"])
    if "on_device" in values:
        values["on_device"] = segmenter_config_from_mapping(values["on_device"], "[on_device]")
    for key in ("video_out", "png_dir", "trace", "record"):
        if key in values:
            values[key] = Path(values[key])
    return ClientConfig(**values)


def load_client_config(path: Path) -> ClientConfig:
    """Read a ClientConfig from a TOML file; ConfigError (a ValueError) naming the file and the
    key for a bad one."""
    return load_config(path, ClientConfig, client_config_from_mapping)
