"""The ``edgeis`` tracker: edge masks carried to every frame by visual odometry (paper III).

Modules, one concept each: ``tracker`` (``VoMaskTracker``, the ``MaskTracker`` that carries each
object by the first strategy that can and draws them far to near), ``strategy`` (what the
strategies share: the object as the current frame sees it, the carried mask, the fit-then-draw
contract), the strategies in the order they are tried: ``rigid`` (``vo`` / ``vo-object``: the
contour through 3D by the camera's or the object's own motion), ``homography`` (a close
homography of the object's tracks), ``flow`` (dense flow around a deforming object), ``sparse``
(the fallback: a loose homography, a shift, or hold); and the pieces they use: ``labels``
(instance labels of the features, mask geometry), ``mask_prediction`` (a contour carried
through 3D, III-C, and the k-nearest search for its depths), ``appearance`` (an object's colours
deciding its contour after a flow warp).
"""
