"""Numba when it is installed, plain Python when it is not.

The row-map code must run on a robot that has NumPy and onnxruntime only, yet the simulator calls
the very same functions from compiled kernels. Decorating with `njit` from here gives compiled code
where Numba exists and the identical pure-Python function elsewhere.
"""

from __future__ import annotations

import os

try:  # pragma: no cover - exercised by whichever environment runs the tests
    import numba

    HAVE_NUMBA = True
    # Numba's default OpenMP layer brings a second libgomp beside PyTorch's; after every parallel
    # kernel its worker threads spin, and PyTorch's small per-step ops then ran up to 20x slower on
    # 2 cores (an evaluation rollout: 42 s against 2 s). The workqueue layer blocks instead of
    # spinning and casts as fast (docs/simulator.md). NUMBA_THREADING_LAYER still overrides this.
    if "NUMBA_THREADING_LAYER" not in os.environ:
        numba.config.THREADING_LAYER = "workqueue"

    def njit(*args, **kwargs):
        kwargs.setdefault("cache", True)
        kwargs.setdefault("nogil", True)
        return numba.njit(*args, **kwargs)

    prange = numba.prange
except ImportError:  # pragma: no cover
    HAVE_NUMBA = False

    def njit(*args, **kwargs):
        if args and callable(args[0]):
            return args[0]
        return lambda f: f

    prange = range
