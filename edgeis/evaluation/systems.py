"""The compared systems (paper VI-B) and ablations (VI-E), as configurations of one client.

Each is a device tracker, an offload policy, a frame codec and whether the edge runs the
contour-instructed acceleration (CIIA). What each approximates:

* ``edgeis``: VO mask transfer (MAMT), keyframe policy, region-quality tiles (CFRS), CIIA.
* ``eaar``: motion-vector tracker, send when idle, whole-frame JPEG (EAAR's dynamic RoI
  encoding of tracked boxes is not implemented: an approximation).
* ``edgeduet``: KCF box tracker, send when idle, whole-frame JPEG (EdgeDuet's tile offloading
  of small objects is not implemented: an approximation).
* ``best-effort``: send every frame when idle, motion-vector tracking (the paper's baseline).
* ``edgeis-old-default``: VO mask transfer, send every frame when idle, region-quality tiles,
  the full model time: the reference the default system (``edgeis``) is measured against.
* ``edgeis-best-effort``: ``edgeis-old-default`` with CIIA: what ``edgeis-client`` and
  ``edgeis-server`` run by default while the keyframe policy does not beat sending whenever
  idle on accuracy.
* ablations: ``edgeis-no-mamt`` (motion vectors instead of VO), ``edgeis-no-ciia`` (the full
  model time), ``edgeis-no-cfrs`` (whole-frame JPEG); ``edgeis-2d``: the VO tracker carrying
  every object in 2D (``--tracker edgeis-2d``).

* ``bound`` (sim only): ``edgeis``'s edge timing (CIIA) and send size with frames sent whenever
  the device is idle, shown by the transfer bound (``edgeis.evaluation.transfer_bound``: each
  object where the newest result's frame saw it, from the ground truth): the ceiling of any
  tracker that carries the last result under this network and edge. ``bound-all`` shows each
  object where any result so far saw it (the ceiling of a tracker that remembers every result).
  Neither is a system a device can run.

* ``mobile-only``: the model on the device (``edgeis.client.on_device``): it runs whenever the
  device's accelerator is free, the device shows its latest masks unmoved ("hold") in between,
  nothing crosses the network. Its model time is a mobile profile's (``--mobile-profile``).

``eaar``, ``edgeduet``, ``best-effort`` and ``edgeis-old-default`` send their frames as captured,
as those systems do; the others at the client's default send size (``auto``: at the model's input
size while the uplink is what holds results back).
"""

from __future__ import annotations

from dataclasses import dataclass

from edgeis.client.config import SEND_CAPTURED, ClientConfig
from edgeis.encoding.config import EncodingConfig


@dataclass(frozen=True, kw_only=True)
class SystemSpec:
    """One system: ``edgeis-client`` settings plus the edge's acceleration."""

    name: str
    tracker: str
    policy: str
    codec: str
    accelerated: bool
    on_device: bool = False
    sim_only: bool = False  # an evaluation tool (the bound): no edgeis-client runs it
    send_size: str = ClientConfig.send_size  # the client's default
    # The region codecs' (high, medium, low) tile qualities; None: the client's default.
    tile_qualities: tuple[int, int, int] | None = None

    def encoding(self) -> EncodingConfig:
        """The client's ``[encoding]`` settings of this system."""
        if self.tile_qualities is None:
            return EncodingConfig()
        high, medium, low = self.tile_qualities
        return EncodingConfig(high=high, medium=medium, low=low)

    def tile_qualities_text(self) -> str | None:
        """The tile qualities as the JSON of a run records them ("90/80/30"); None: the
        client's default."""
        return None if self.tile_qualities is None else "/".join(map(str, self.tile_qualities))

    def client_flags(self, *, on_device_ms: float = 0.0) -> list[str]:
        """The ``edgeis-client`` flags of this system (``on_device_ms``: the modelled time of
        the on-device oracle, for ``on_device`` systems)."""
        flags = ["--tracker", self.tracker, "--policy", self.policy, "--codec", self.codec,
                 "--send-size", self.send_size]  # fmt: skip
        if self.tile_qualities is not None:
            for level, quality in zip(("high", "medium", "low"), self.tile_qualities, strict=True):
                flags += [f"--encoding-{level}", str(quality)]
        if self.on_device:
            flags += ["--on-device", "oracle", "--on-device-ms", str(on_device_ms)]
        return flags


SYSTEMS: dict[str, SystemSpec] = {
    s.name: s
    for s in (
        SystemSpec(name="edgeis", tracker="edgeis", policy="keyframe", codec="jpeg-tiles",
                   accelerated=True),
        SystemSpec(name="edgeis-old-default", tracker="edgeis", policy="best-effort",
                   codec="jpeg-tiles", accelerated=False, send_size=SEND_CAPTURED),
        SystemSpec(name="edgeis-best-effort", tracker="edgeis", policy="best-effort",
                   codec="jpeg-tiles", accelerated=True),
        SystemSpec(name="eaar", tracker="eaar", policy="best-effort", codec="jpeg",
                   accelerated=False, send_size=SEND_CAPTURED),
        SystemSpec(name="edgeduet", tracker="edgeduet", policy="best-effort", codec="jpeg",
                   accelerated=False, send_size=SEND_CAPTURED),
        SystemSpec(name="best-effort", tracker="eaar", policy="best-effort", codec="jpeg",
                   accelerated=False, send_size=SEND_CAPTURED),
        SystemSpec(name="mobile-only", tracker="hold", policy="best-effort", codec="jpeg",
                   accelerated=False, on_device=True),
        SystemSpec(name="edgeis-no-mamt", tracker="eaar", policy="keyframe",
                   codec="jpeg-tiles", accelerated=True),
        SystemSpec(name="edgeis-no-ciia", tracker="edgeis", policy="keyframe",
                   codec="jpeg-tiles", accelerated=False),
        SystemSpec(name="edgeis-no-cfrs", tracker="edgeis", policy="keyframe", codec="jpeg",
                   accelerated=True),
        SystemSpec(name="bound", tracker="bound", policy="best-effort", codec="jpeg",
                   accelerated=True, sim_only=True),
        SystemSpec(name="bound-all", tracker="bound-all", policy="best-effort", codec="jpeg",
                   accelerated=True, sim_only=True),
        SystemSpec(name="edgeis-2d", tracker="edgeis-2d", policy="keyframe", codec="jpeg-tiles",
                   accelerated=True),
    )
}  # fmt: skip


def resolve_systems(names: str) -> list[SystemSpec]:
    """Systems from a comma-separated list (ValueError naming the unknown ones)."""
    chosen = [n.strip() for n in names.split(",") if n.strip()]
    unknown = [n for n in chosen if n not in SYSTEMS]
    if unknown:
        raise ValueError(f"unknown systems {unknown}; known: {sorted(SYSTEMS)}")
    return [SYSTEMS[n] for n in chosen]
