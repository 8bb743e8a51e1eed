"""``python -m edgeis.client.vo.bench``: runs ``edgeis.bench.vo`` (the benchmark lives there)."""

import runpy

if __name__ == "__main__":
    runpy.run_module("edgeis.bench.vo", run_name="__main__", alter_sys=True)
