"""The field simulation: many devices sharing edge servers on one virtual clock.

* ``engine``: devices and edge servers on a ``VirtualClock``; ``edgeis.evaluation.sim`` is its
  one-device case.
* ``clock``: the virtual time (an event queue) and each device's two seeded link directions.
* ``device``: a simulated device (its ``DevicePipeline``, link and bookkeeping).
* ``edge``: a simulated edge server (the live server's admission and ``BatchScheduler``), and
  the evaluation orders no server runs (``oracle``, by the ground truth; ``new-content``, by the
  device's own signals).
* ``costs``: the edge's model time per batch (a named profile or a ``bench edge`` JSON).
* ``report``: the per-device, per-server and overall figures of a run, fairness, the knee.
* ``headroom``: what any serving order could add to a run, estimated from the run itself.
* ``plots``: its figures (matplotlib).
* ``command``: ``edgeis field``.
* ``signals``: what a device knows of its own error, against its shown IoU in a field run.
"""
