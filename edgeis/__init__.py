"""edgeIS: edge-assisted real-time instance segmentation on mobile devices ("transfer + infer").

Packages and modules, lowest first (``tests/test_package_structure.py`` keeps each importing only
its own layer and those below): ``protocol`` (the wire format, no I/O), ``camera`` (pinhole
intrinsics), ``configspec`` (a config field's help, unit, choices and bounds, declared once),
``configfile`` (TOML checked against the config dataclasses), ``configflags`` (command-line flags
derived from them), ``provenance`` (where a result came from), ``runtime`` (event loop,
logging); ``masks`` (masks <-> contour rings), ``security`` (TLS, access control), ``datasets``
(frame sources), ``netem`` (link emulation);
``scoring`` (IoU, matching); ``encoding`` (frame and reply encoding), ``transport`` (the
transport interface: zenoh, in-memory); ``server`` (the edge), ``client`` (the device);
``processes`` (server and device child processes); ``evaluation`` (the compared systems,
simulated and live), ``loadtest`` (the field deployment live), ``training`` (the bundled
model); ``bench`` (benchmarks), ``demo`` (``edgeis demo``), ``configdoc``
(``docs/configuration.md``), ``report`` (``docs/results.md``); ``cli`` (the ``edgeis`` command).
"""

__version__ = "0.1.0"
