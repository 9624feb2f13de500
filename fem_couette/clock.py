"""How long this process has run, so that a result's wall time counts its start-up too (the interpreter and
the imports of DOLFINx, PETSc and SciPy: about as long as a small solve)."""

from __future__ import annotations

import os
import time

_IMPORTED = time.perf_counter()  # the console script imports this module first


def process_age() -> float:
    """Seconds since this process started: on Linux its start time (/proc/self/stat, clock ticks since boot)
    against CLOCK_BOOTTIME; elsewhere the time since this module was imported."""
    try:
        with open("/proc/self/stat") as stat:
            fields = stat.read().rsplit(")", 1)[1].split()  # the command name, in parentheses, may hold spaces
        started = int(fields[19]) / os.sysconf("SC_CLK_TCK")  # field 22 of proc(5): starttime
        return time.clock_gettime(time.CLOCK_BOOTTIME) - started
    except (OSError, ValueError, AttributeError, IndexError):
        return time.perf_counter() - _IMPORTED
