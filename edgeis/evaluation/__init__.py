"""Evaluation: the compared systems run on scored sources, simulated or live, and their figures.

Modules: ``systems`` (the compared systems and ablations as client configurations),
``edge_profiles`` (named edge model latencies for the simulation), ``sim`` (one device and its edge
on a virtual clock), ``field`` (many devices sharing edge servers on one virtual clock), ``runs``
(one system on one source, and the JSON row of its runs), ``eval_command`` (``edgeis eval``),
``paper`` (the paper's experiment set), ``transfer_eval`` and ``transfer_bound`` (``edgeis
transfer-eval``: mask transfer between edge results), ``pose_eval`` (VO pose accuracy),
``accel_eval`` (``edgeis accel-eval``: contour-instructed inference on full sequences against the
stock model), ``ciia_sweep`` (the share of the model's time at which the default system gains a
given mean IoU over the old default), ``plots`` (the paper's figures from the JSON), ``flags`` (the
flags ``edgeis eval`` and ``edgeis field`` share) and ``progress`` (a text progress bar). Scoring
itself (IoU, matching, accumulated metrics) is ``edgeis.scoring``, shared with the device.
"""
