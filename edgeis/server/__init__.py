"""The edge: the segmentation service many devices share (paper IV, VI).

Modules, one concept each. The core without I/O: ``scheduling`` (the queue and the batching
rules: which requests the model runs next), ``admission`` (identities, Hello before Infer, the
per-identity budgets), ``ratelimit`` (a token bucket per client), ``search`` (when a request
with priors still gets a full-frame search). A request's path: ``service`` (Hello, Infer,
liveliness and Stats on the transport) -> ``intake`` (checks, budget, source, decode) with
``imageguard`` (image headers before any decoder) and ``decodepool`` (decoding off the model
thread) -> ``batcher`` (the scheduling rules on the monotonic clock, the model in a thread) ->
``worker`` and ``inference`` (one batch: decode, segment, contours) with ``isolation`` (a failed
batch run again one request at a time). The model: ``segmenters`` (by name: the Mask R-CNN,
the oracle) and ``models`` (the compact architecture and the accelerated parts of paper IV),
``hardware`` (the batch limit and precision for the hardware found). Running it: ``config``,
``daemon`` (the ``edgeis-server`` command), ``status`` (the periodic status line), ``metrics``
(the Prometheus endpoint), ``arenas`` (bounded allocator arenas). Its benchmarks are in
``edgeis.bench`` (``edge``, ``layout``, ``threads``, ``decode``).
"""
