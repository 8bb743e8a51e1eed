"""Device (client) configuration as data: a TOML file (deploy/client.toml) overridable by flags.

Each field declares its help, unit, bounds and flag once (``edgeis.configspec.setting``); the
TOML loader, the client's flags and ``docs/configuration.md`` are derived from them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from edgeis.client.keyframes import POLICIES, KeyframeConfig
from edgeis.client.trackers import TRACKERS
from edgeis.client.vo.odometry import TrackingParams
from edgeis.configfile import config_from_mapping, load_config
from edgeis.configspec import check_settings, setting
from edgeis.encoding.config import EncodingConfig
from edgeis.encoding.encoders import ENCODERS
from edgeis.netem.profiles import PROFILE_NAMES, TRACE_PREFIX
from edgeis.protocol import validate_name
from edgeis.protocol.limits import MAX_FPS
from edgeis.server.config import SegmenterConfig
from edgeis.transport import ZenohSettings

SEND_AUTO, SEND_MODEL, SEND_CAPTURED = "auto", "model", "captured"
SEND_SIZES = (SEND_AUTO, SEND_MODEL, SEND_CAPTURED)
"""``ClientConfig.send_size``: frames at the server model's input size while the uplink is what
holds results back, always at that size, or always as captured."""


@dataclass(frozen=True, kw_only=True)
class ClientConfig:
    """One device's settings."""

    client_id: str = setting("device-0", help="name of this device (1..64 of [A-Za-z0-9_.-])")
    source: str = setting(
        "synthetic:medium",
        help="frame source: synthetic:PRESET | davis:ROOT:SEQ | folder:DIR | video:PATH",
    )
    fps: float | None = setting(
        None, above=0, max=MAX_FPS, default_words="the source's", help="capture rate"
    )
    zenoh: ZenohSettings = setting(
        factory=ZenohSettings.for_client, flag=None,
        default_words="a peer connecting to tcp/127.0.0.1:7447",
        help="the zenoh session (flags: --mode, --connect, --listen, --zenoh-config)",
    )  # fmt: skip
    server_id: str | None = setting(
        None, default_words="choose by liveliness and load", help="use this edge server"
    )
    request_timeout_s: float = setting(
        2.0, above=0, flag="timeout", metavar="S", help="per-request deadline"
    )
    warmup_timeout_s: float = setting(
        20.0, above=0,
        help="deadline of the first request after a Hello to a server (it may still be warming "
        "its model up)",
    )  # fmt: skip
    server_wait_s: float = setting(
        10.0, min=0, flag="server-wait", metavar="S",
        help="how long to wait for an edge server at start",
    )  # fmt: skip
    jpeg_quality: int = setting(
        90, min=1, max=100, metavar="Q", help="quality of the whole-frame still codecs"
    )
    max_in_flight: int = setting(1, min=1, metavar="K", help="requests outstanding at most")
    tracker: str = setting("edgeis", choices=TRACKERS, help="mask tracker")
    vo: TrackingParams = setting(
        factory=TrackingParams, flag="vo-",
        help="the visual odometry of the edgeis trackers (edgeis.client.vo.odometry)",
    )  # fmt: skip
    policy: str = setting(
        "best-effort", choices=POLICIES,
        help="when frames are sent: best-effort (whenever a slot is free) or keyframe (on new "
        "content, a static object's drift, object motion, low transfer confidence, a mask's age "
        "or periodic refresh; knobs in [keyframe])",
    )  # fmt: skip
    keyframe: KeyframeConfig = setting(
        factory=KeyframeConfig, flag="keyframe-", help="knobs of the keyframe policy"
    )
    codec: str = setting(
        "jpeg-tiles", choices=ENCODERS,
        help="frame encoder (edgeis.encoding.encoders; knobs in [encoding])",
    )  # fmt: skip
    send_size: str = setting(
        "auto", choices=SEND_SIZES,
        help="model: frames scaled down to the size the server's model resizes them to (its "
        "HelloReply), about half the bytes up, at a small cost in mask accuracy; captured: as "
        "the camera gives them; auto: at the model's size until the link is measured and while "
        "a captured frame would take longer to go up than the model takes on it, and at the "
        "encoding's thin_* qualities while even the smaller frame would (edgeis.client.uplink; "
        "docs/design-notes.md)",
    )  # fmt: skip
    encoding: EncodingConfig = setting(
        factory=EncodingConfig, flag="encoding-", help="tiles and per-region qualities"
    )
    network: str = setting(
        "none", metavar="PROFILE",
        help=f"emulated link between device and edge: {', '.join(PROFILE_NAMES)} (none: direct) "
        f"or {TRACE_PREFIX}UP[,DOWN] (trace files)",
    )  # fmt: skip
    network_seed: int = setting(0, help="seed of the emulated link")
    video_out: Path | None = setting(None, flag="video", help="write an overlay MP4 here")
    png_dir: Path | None = setting(None, help="write overlay PNGs into this folder")
    on_device: SegmenterConfig | None = setting(
        None, flag="on-device-", default_words="offload to the edge",
        rename={"name": "on-device", "oracle_per_image_ms": "on-device-ms",
                "weights": "on-device-weights"},
        help="a segmenter the device runs itself instead of offloading (the mobile-only "
        "system, edgeis.client.on_device; the server's [segmenter] keys, started by "
        "--on-device NAME)",
    )  # fmt: skip
    preload: bool = setting(
        False,
        help="read the run's frames into memory before its clock starts (as a camera delivers "
        "them for free; rendering or decoding them would be charged to the device's loop: "
        "edgeis.datasets.preload)",
    )
    trace: Path | None = setting(
        None, help="write one JSON line per frame and per edge result here (edgeis.client.trace)"
    )
    record: Path | None = setting(
        None,
        help="write every request sent, with its send time, here (edgeis.client.recording: a "
        "stream edgeis loadtest --replay plays back)",
    )
    pacing: float = setting(
        1.0, min=0,
        help="pace sends so that requests wait about this many of the server's model calls in "
        "its queue: after each reply the hold before the next send moves by half of how much "
        "longer or shorter the request waited (0 = off; edgeis.client.pipeline)",
    )  # fmt: skip

    def __post_init__(self) -> None:
        check_settings(self)
        validate_name("client_id", self.client_id)
        if self.server_id is not None:
            validate_name("server_id", self.server_id)


def client_config_from_mapping(data: Mapping[str, Any]) -> ClientConfig:
    """A ClientConfig from a parsed TOML document (tables [zenoh] for the session, [keyframe]
    and [encoding] for the policy's and the encoder's knobs, [on_device] for a segmenter)."""
    return config_from_mapping(ClientConfig, data)


def load_client_config(path: Path) -> ClientConfig:
    """Read a ClientConfig from a TOML file; ConfigError (a ValueError) naming the file and the
    key for a bad one."""
    return load_config(path, ClientConfig)
