"""Work refusal: a command estimates its run time and memory before the first compile and refuses,
with the estimate, what this machine cannot finish."""

from __future__ import annotations

import os

from . import UsageError


#: rates behind the refusal estimates (two CPU cores, NoA 4, docs/performance.md): integration
#: steps per second of one swim, and swimmer-steps per second of a large batch
SINGLE_STEPS_PER_S = 1.0e4


BATCH_STEPS_PER_S = 7.0e5


#: work estimated to take longer than this is refused up front, with the estimate: a day for the
#: batch commands (sweep, optimize), an hour for one swim (simulate, animate)
MAX_ESTIMATE_S = 24 * 3600.0


MAX_SWIM_ESTIMATE_S = 3600.0


def _duration_text(seconds: float) -> str:
    for unit, size in (("days", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if seconds >= size:
            return f"{seconds / size:.3g} {unit}"
    return f"{seconds:.3g} s"


def check_work(what: str, swims: float, steps_per_swim: float, *, memory_bytes: float = 0.0,
               limit_s: float = MAX_ESTIMATE_S) -> None:
    """Refuse, before any compile, work this machine cannot finish: an estimated run time over
    ``limit_s`` or memory over half of the machine's.  The message gives the estimate."""
    rate = SINGLE_STEPS_PER_S if swims <= 1 else BATCH_STEPS_PER_S
    estimate = swims * steps_per_swim / rate
    if estimate > limit_s:
        raise UsageError(f"{what} is {swims:.3g} swim(s) × {steps_per_swim:.3g} steps, about {_duration_text(estimate)} "
                         f"on two CPU cores (at {rate:.2g} steps/s); refused as over {_duration_text(limit_s)}")
    try:
        ram = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):  # not POSIX: no memory check
        return
    if memory_bytes > 0.5 * ram:
        raise UsageError(f"{what} needs about {memory_bytes / 2**30:.3g} GiB of memory, over half of this machine's "
                         f"{ram / 2**30:.3g} GiB; refused")
