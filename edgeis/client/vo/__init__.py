"""Monocular visual odometry with an object-labelled map, for motion-aware mask transfer.

Modules, one concept each: ``camera`` (pinhole projection), ``features`` (corners with grid
bucketing, two-scale LK tracking, gated ORB matching), ``frame`` (what is kept per frame), ``map``
(feature tracks and their 3D points, bounded), ``initializer`` (two-view start and its bundle
adjustment), ``pose`` (PnP RANSAC and robust refinement), ``tracking`` (the per-frame VO loop),
``labels`` (instance labels and mask geometry), ``mask_prediction`` (contour projection),
``fallback`` (2D transfer), ``mask_tracker`` (the ``edgeis`` MaskTracker), ``timing`` and
``bench`` (the per-frame cost benchmark).
"""
