"""The machine a figure was measured on, described once for the demo's report, the benchmarks
and the viewer: CPU model, cores (all, and those this process may use), load, Python and
platform.

>>> from tspvol import machine
>>> d = machine.describe()
>>> d["usable_cores"] >= 1 and d["cores"] >= d["usable_cores"]
True
"""

from __future__ import annotations

import os
import platform

__all__ = ["describe", "cpu_model", "usable_cores", "load_average"]


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo`` on Linux, else what ``platform`` knows)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def usable_cores() -> int:
    """Cores this process may run on: the affinity mask, which containers and ``taskset``
    restrict, else every core."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def load_average() -> float | None:
    """The 1-minute load average (None where the system has none): other work on the machine
    shows in every timing."""
    try:
        return os.getloadavg()[0]
    except (AttributeError, OSError):
        return None


def describe() -> dict:
    """``cpu``, ``cores``, ``usable_cores``, ``load`` (1-minute average, None if unknown),
    ``platform``, ``python`` and ``numpy`` (versions), as JSON-ready values."""
    import numpy as np

    return {
        "cpu": cpu_model(),
        "cores": os.cpu_count() or 1,
        "usable_cores": usable_cores(),
        "load": load_average(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": np.__version__,
    }
