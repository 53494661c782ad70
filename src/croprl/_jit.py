"""Numba when it is installed, plain Python when it is not.

The row-map code must run on a robot that has NumPy and onnxruntime only, yet the simulator calls
the very same functions from compiled kernels. Decorating with `njit` from here gives compiled code
where Numba exists and the identical pure-Python function elsewhere.
"""

from __future__ import annotations

try:  # pragma: no cover - exercised by whichever environment runs the tests
    import numba

    HAVE_NUMBA = True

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
