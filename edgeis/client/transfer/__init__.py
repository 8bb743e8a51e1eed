"""The ``edgeis`` tracker: edge masks carried to every frame by visual odometry (paper III).

Modules, one concept each: ``tracker`` (``VoMaskTracker``, the ``MaskTracker`` that picks a
transfer for each object and draws them far to near), ``labels`` (instance labels of the
features and mask geometry), ``mask_prediction`` (a contour carried through 3D, III-C),
``sparse`` (2D transfer by an object's sparse tracks: homography, shift, hold), ``appearance``
(an object's colours deciding its contour after a flow warp).
"""
