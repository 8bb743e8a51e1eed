"""Benchmarks: what each part costs, measured against a reference in the same run.

Modules: ``command`` (``edgeis bench NAME``), ``edge`` (``edgeis bench edge``: contour-instructed
inference, paper IV, and the batching throughput), ``encode`` and ``encode_accuracy``
(``edgeis bench encode``: region-quality codecs and reply sizes, paper V, and the IoU they
cost), ``layout`` (the server's memory layouts), ``threads`` (a batch over a CPU's cores),
``decode`` (progressive-JPEG decode cost and the header guard), ``device`` (the device's
per-frame steps), ``vo`` (the ``edgeis`` mask tracker against dense flow; also run as
``python -m edgeis.client.vo.bench``), ``render`` (synthetic frame rendering), ``calibration``
(how often the server's start-up batch calibration repeats its choice), ``pruning`` (the
server's cost of a request's regions, by their number), ``demo_ab`` (the live demo with the
accelerated and the stock model, alternating) and ``timing`` (the median-of-repeats helper
they share). Each is run as ``python -m edgeis.bench.NAME``
unless a command above names it.
"""
