"""Monocular visual odometry with an object-labelled map, for motion-aware mask transfer.

Modules, one concept each: ``pinhole`` (pinhole projection and rigid transforms), ``features``
(FAST corners with grid bucketing, two-scale LK tracking), ``frame`` (what is kept per frame),
``map`` (feature tracks and their 3D points, bounded), ``initializer`` (two-view start and its
bundle adjustment), ``pose`` (PnP RANSAC and robust refinement; a moving object's own motion,
Eq. 6), ``odometry`` (the per-frame VO loop), ``timing`` (per-stage wall time) and ``bench``
(runs ``edgeis.bench.vo``, the per-frame cost benchmark of the ``edgeis`` tracker). The mask
transfer built on it is ``edgeis.client.transfer``.
"""
