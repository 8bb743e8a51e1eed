"""The field simulation: many devices sharing edge servers on one virtual clock.

* ``engine``: devices (``DevicePipeline`` + seeded links) and edge servers (the live server's
  admission and ``BatchScheduler``) on a ``VirtualClock``; ``edgeis.evaluation.sim`` is its
  one-device case.
* ``costs``: the edge's model time per batch (a named profile or a ``bench edge`` JSON).
* ``report``: the per-device, per-server and overall figures of a run, fairness, the knee.
* ``command``: ``edgeis field``.
"""
