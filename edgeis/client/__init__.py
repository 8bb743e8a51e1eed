"""The device: capture, mask tracking between edge results, offloading, display.

Modules, one concept each. The contract: ``interfaces`` (``TrackedMask``, ``MaskTracker``,
``TrackerSignals``), imported by everything below and importing none of it. The trackers:
``trackers`` (every tracker by name, and the baselines), ``transfer`` (the ``edgeis``
motion-aware mask transfer), ``vo`` (the visual odometry it runs on), ``flow_warp`` (dense flow
around a mask, shared by both). The offload: ``keyframes`` (the policies by name, the keyframe
policy of paper V among them, and the signals it reads), ``slots`` (requests in flight),
``identity`` (which edge instance is which shown object), ``uplink`` (whether frames go at the
model's input size). The core without I/O: ``pipeline`` (frames and replies in, masks and
requests out) and its ``observers``, ``report``, ``trace``, ``recording``, ``overlay``. The live
device: ``device`` (the capture loop), ``edge`` (the client stub), ``discovery`` (which servers
are up), ``on_device`` (the ``mobile-only`` model), ``status``, ``config``, ``app`` (the
``edgeis-client`` command). Its benchmarks are in ``edgeis.bench`` (``device``, ``vo``).
"""
