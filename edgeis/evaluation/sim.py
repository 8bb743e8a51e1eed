"""Sim mode: one device and its edge server on a virtual clock, with the live components.

A one-device field (``edgeis.evaluation.field.engine``): the device is a ``DevicePipeline``
(its tracker, offload policy, region encoder and metrics), the edge the server's real
admission, scheduler and ``BatchInference`` over the ground-truth oracle (decode, contour
extraction) or the server's Mask R-CNN on the encoded frames (``EdgeModel``), with the model's
time taken from an edge profile (``edge_profiles``); the network
is netem's ``LinkScheduler`` per direction (seeded, so delays are deterministic). The server
runs one request at a time in arrival order (batches of one, no batching wait), the figures
the edge profiles give. Device steps cost the CPU time the device thread spent on them here
(``DeviceTiming.measured``) or fixed figures.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from edgeis.client.report import ClientReport
from edgeis.evaluation.edge_profiles import EdgeProfile
from edgeis.evaluation.field.costs import from_profile
from edgeis.evaluation.field.engine import (
    DeviceSpec,
    DeviceTiming,
    EdgeModel,
    EdgeSpec,
    FieldConfig,
    FieldWorld,
)
from edgeis.evaluation.systems import SystemSpec
from edgeis.netem import resolve_profile

__all__ = ["DeviceTiming", "EdgeModel", "SimConfig", "simulate"]

SIM_DEVICE_ID = "sim-device"
SIM_SERVER_ID = "sim-edge"
ONE_AT_A_TIME = EdgeSpec(
    max_batch=1, max_wait_ms=0.0, queue_capacity=1024, order="arrival", rate_limit_per_s=None
)


@dataclass(frozen=True, kw_only=True)
class SimConfig:
    """One simulated run: ``system`` on ``source`` over ``network`` against ``edge``, s.

    mobile: the device's own model time, for on-device systems (mobile-only); required there.
    model: the edge's Mask R-CNN on the encoded frames; None: the ground-truth oracle.
    """

    system: SystemSpec
    source: str
    network: str
    edge: EdgeProfile
    seconds: float
    seed: int = 0
    timing: DeviceTiming = field(default_factory=DeviceTiming)
    mobile: EdgeProfile | None = None
    request_timeout_s: float = 2.0
    model: EdgeModel | None = None


def simulate(config: SimConfig) -> ClientReport:
    """Run one simulated device (see the module docstring) and return its report."""
    device = DeviceSpec(
        name=SIM_DEVICE_ID, source=config.source, network=config.network,
        profile=resolve_profile(config.network), seed=config.seed,
    )  # fmt: skip
    field = FieldConfig(
        system=config.system, devices=(device,), edge=from_profile(config.edge),
        seconds=config.seconds, server=ONE_AT_A_TIME, timing=config.timing,
        request_timeout_s=config.request_timeout_s,
        mobile_ms=(
            None if config.mobile is None else config.mobile.latency_ms(accelerated=False)
        ),
        server_ids=(SIM_SERVER_ID,), model=config.model,
    )  # fmt: skip
    world = FieldWorld(field)
    world.run()
    (only,) = world.devices
    only.recorder.server_id = SIM_SERVER_ID
    return only.report()
