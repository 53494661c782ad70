"""glibc's allocator, told to keep the step's big buffers instead of handing them back every step.

Every env step allocates a few buffers of megabytes and frees the last step's: the frame history
(1024 x 3 x 30 x 30 float32, 11 MB, new each step so that an observation handed out never changes),
the caster's row maps (3.7 MB), the observation. glibc serves a block that large with its own mmap
and unmaps it on free, or trims the heap top back to the system, so the next step faults every page
in again: 1 300-1 700 page faults and 3-4 ms of system time a step at 1024 environments, a quarter of
the step's time outside the LiDAR kernel. With the mmap threshold at glibc's largest (32 MiB) and the
heap trimmed only past 256 MiB free, the blocks come back from the heap: ~70 faults and 0.5 ms a
step, for ~10 MB more resident memory (measured with scripts/profile_step.py's counters).

Only on glibc (Linux), once per process, and not where the user set the allocator already
(MALLOC_MMAP_THRESHOLD_, MALLOC_TRIM_THRESHOLD_ or GLIBC_TUNABLES in the environment).
"""

from __future__ import annotations

import ctypes
import os
import sys

M_TRIM_THRESHOLD = -1  # mallopt's parameter numbers (malloc.h)
M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD = 32 * 2**20  # bytes, glibc's largest: blocks below it come from the heap
TRIM_THRESHOLD = 256 * 2**20  # bytes of free heap top kept before any is returned to the system
USER_SETTINGS = ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_", "GLIBC_TUNABLES")

_state = {"set": None}  # None: not tried yet; then whether the thresholds are ours


def keep_freed_memory() -> bool:
    """Set the two thresholds (once per process). True when they are set, False where this is not
    glibc or the user's environment chooses them."""
    if _state["set"] is None:
        _state["set"] = _set_thresholds()
    return _state["set"]


def _set_thresholds() -> bool:
    if not sys.platform.startswith("linux") or any(name in os.environ for name in USER_SETTINGS):
        return False
    try:
        libc = ctypes.CDLL(None)
        if not hasattr(libc, "gnu_get_libc_version"):  # musl and others: their mallopt means something else
            return False
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    # mallopt returns 1 on success; the trim threshold also stops glibc moving the mmap threshold itself
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))
