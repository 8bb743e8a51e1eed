"""Network emulation for the client-server path, in the application (no kernel netem).

Modules: ``link`` (a direction's seeded delivery schedule, and its player on the real clock),
``profiles`` (the named WiFi and LTE profiles and their sources), ``traces`` (delivery traces
from real captures), ``loss`` (Bernoulli and Gilbert-Elliott loss), ``proxy`` (the shaping TCP
proxy), ``mix`` (which link each device of a load test gets).

Design: a shaping TCP proxy
---------------------------
:class:`ShapingProxy` sits between the zenoh endpoints: the client's zenoh session connects
to the proxy's port and the proxy connects to the server's endpoint. Bytes client -> server
cross the uplink emulator, server -> client the downlink emulator. It shapes the real bytes
zenoh sends, needs no change in zenoh, and works across processes (the server and client
may be separate programs; only the client's ``connect`` endpoint changes). In-process use is
``async with ShapingProxy(...) as proxy``; as a process of its own,
``python -m edgeis.netem --target HOST:PORT --network lte`` prints the port to connect to.

Each direction is a :class:`LinkScheduler` (:mod:`.link`): a pure, seeded function of the
profile and the packets' arrival times and sizes to their delivery times, tested on virtual
time. A :class:`LinkPipe` plays that schedule on the real clock with asyncio, sleeping to
within 1 ms of a delivery and spinning the rest (back-to-back deliveries skip the spin, so
a bulk transfer does not burn a core). Per direction the link has a bottleneck
(token-bucket rate, or trace-driven delivery opportunities), a bounded drop-tail queue,
propagation delay with jitter (no reordering unless asked), Bernoulli or Gilbert-Elliott
loss and outage windows; :mod:`.profiles` holds the named profiles and their sources.

Loss on a byte stream
---------------------
TCP is a reliable byte stream, so a lost packet cannot vanish. Each loss is modelled as that
packet's retransmission, sent again after an RTO-style delay of max(200 ms, 2 x base RTT)
(doubling on repeats) and delivered in order, so later bytes wait behind it: head-of-line
blocking, as TCP shows over a lossy link. An outage (100 % loss for S seconds) holds all
bytes until it ends.

Limits
------
* The proxy terminates TCP on both sides, so the emulated link sits behind real loopback
  TCP: there is no congestion control reacting to the emulated loss, and a retransmission
  always costs a full RTO (TCP's fast retransmit would often recover in one RTT). This is
  the pessimistic end of what TCP does.
* The proxy reads from a sender only while the bottleneck queue has room, so a TCP stream
  is flow-controlled rather than tail-dropped; queue overflow turns into waiting in the
  sender's socket buffer. Tail drops (and their retransmissions) show up when a scheduler
  is fed directly, e.g. in ``"datagram"`` mode.
* A resend's capacity is charged right behind the lost copy and only its delivery waits
  for the RTO, so the bottleneck keeps serving other bytes (as TCP keeps sending new
  segments) while this flow's later bytes wait behind the hole.
* Rates count payload bytes (no IP/TCP/zenoh header overhead is added); packets are cut at
  ``mtu_bytes`` of payload.
* Timing: a delivery after a pause typically lands within tens of microseconds of its due time,
  back-to-back ones within about 1 ms (not accumulating); a busy event loop delivers late.
  Measurements through loopback also pay about 0.2 ms per real TCP hop.
* Without reordering, a packet whose jitter would let it overtake waits for the one before,
  so the mean delay sits a little above ``delay_ms``.
* Per connection and direction at most 8 MiB wait inside the proxy; beyond that the sender
  is paused even when the profile's queue is unbounded (``none``, ``trace:``).
* An outage started with :meth:`ShapingProxy.set_outage` holds bytes that reach the link
  from then on; bytes accepted earlier keep their schedule.
"""

from edgeis.netem.link import LinkPipe, LinkScheduler, LinkStats, schedule_deliveries
from edgeis.netem.loss import NO_LOSS, LossModel
from edgeis.netem.profiles import (
    PROFILE_NAMES,
    LinkProfile,
    NetworkProfile,
    resolve_profile,
)
from edgeis.netem.proxy import ProxyStats, ShapingProxy
from edgeis.netem.traces import DeliveryTrace, load_mahimahi, load_throughput_csv, load_trace

__all__ = [
    "NO_LOSS",
    "PROFILE_NAMES",
    "DeliveryTrace",
    "LinkPipe",
    "LinkProfile",
    "LinkScheduler",
    "LinkStats",
    "LossModel",
    "NetworkProfile",
    "ProxyStats",
    "ShapingProxy",
    "load_mahimahi",
    "load_throughput_csv",
    "load_trace",
    "resolve_profile",
    "schedule_deliveries",
]
