"""pytest plugin of benchmarks/test_suite.py: JAX's compile-time events of each test, per worker.

Loaded with ``-p _compile_log`` (benchmarks/ on ``PYTHONPATH``); writes one JSON list per pytest
process into ``$MUBOT_COMPILE_LOG_DIR``: ``[test id, event, jitted function, seconds]`` for every
trace, lowering, backend compile and persistent-cache read JAX reports (``jax.monitoring``).  It
sees the test processes only, not the CLI subprocesses or notebook kernels that tests start.
"""

from __future__ import annotations

import json
import os

from jax import monitoring

_EVENTS = {"jaxpr_trace_duration": "trace", "jaxpr_to_mlir_module_duration": "lower",
           "backend_compile_duration": "compile", "cache_retrieval_time_sec": "cache read"}
_current = {"test": None}
_rows: list = []


def _listener(event: str, duration: float, **kwargs) -> None:
    name = _EVENTS.get(event.rsplit("/", 1)[-1])
    if name is not None:
        _rows.append([_current["test"], name, kwargs.get("fun_name"), round(float(duration), 4)])


monitoring.register_event_duration_secs_listener(_listener)


def pytest_runtest_setup(item):
    _current["test"] = item.nodeid


def pytest_sessionfinish(session):
    folder = os.environ.get("MUBOT_COMPILE_LOG_DIR")
    if not folder:
        return
    worker = getattr(session.config, "workerinput", {}).get("workerid", "controller")
    with open(os.path.join(folder, f"{worker}.json"), "w") as f:
        json.dump(_rows, f)
