"""``edgeis loadtest``: the field deployment live, against real edge-server processes.

Modules: ``site`` (a load test's configuration, and the zenoh router and edge servers it starts),
``router`` (the site's zenoh router process), ``command`` (device processes, one real
``edgeis-client`` each, in stages), ``replay`` (thin replaying devices, many a process, sending
recorded request streams at their recorded times) and ``replay_command`` (its stages and ramp),
``watch`` (the servers' published Stats, sampled), ``report`` (a stage's rows and verdicts). The
virtual-clock counterpart is ``edgeis.evaluation.field``.
"""
