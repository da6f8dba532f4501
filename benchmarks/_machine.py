"""Machine and version banner printed by every benchmark."""

from __future__ import annotations

import os
import platform


def banner() -> str:
    import jax
    import jaxlib
    import numpy

    cpu = "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return (
        f"machine: {platform.node()} | {cpu} | {os.cpu_count()} cores | {platform.system()} {platform.release()}\n"
        f"python {platform.python_version()} | jax {jax.__version__} | jaxlib {jaxlib.__version__} | numpy {numpy.__version__}\n"
        f"devices: {jax.devices()} | XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r} | x64={jax.config.jax_enable_x64}"
    )
