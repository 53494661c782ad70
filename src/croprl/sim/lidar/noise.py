"""Range noise and dropout of a return, defined once for both casters.

Each ray draws its randomness from its own counter-based key (croprl.sim.hashing), so a scan's noise
does not depend on which rays a caster skipped, nor on the backend. The functions below are plain
Python on integer keys and float uniforms: the Numba kernel compiles them (`croprl.sim.lidar.kernels`),
the PyTorch path applies them to tensors, and both get the same numbers.
"""

from __future__ import annotations

from statistics import NormalDist

import numpy as np

NOISE_CLIP = 4.0  # sigma: range noise is Gaussian truncated here (the VLP-16 is specified to +-3 cm)
TABLE_BITS = 14  # log2 of the quantile table's size: the top 14 of a key's 24 high bits index it...
FRACTION_BITS = 10  # ...and the next 10 interpolate between neighbouring quantiles
DROPOUT_STREAM = 2  # the counter hashed with a ray's key for its dropout draw


def normal_quantile_table(size: int = 1 << TABLE_BITS) -> np.ndarray:
    """Quantiles of the standard normal truncated at +-NOISE_CLIP, at u = 0, 1/size, ..., 1.

    Looking up a counter-based uniform here (with linear interpolation) is several times cheaper
    than Box-Muller in the caster's inner loop, and gives the same numbers on every backend."""
    unit = NormalDist()
    lo, hi = unit.cdf(-NOISE_CLIP), unit.cdf(NOISE_CLIP)
    u = lo + (hi - lo) * np.arange(size + 1) / size
    table = np.array([unit.inv_cdf(min(max(v, 1e-300), 1 - 1e-16)) for v in u])
    table[0], table[-1] = -NOISE_CLIP, NOISE_CLIP
    return table


NORMAL_TABLE = normal_quantile_table()


def truncated_normal(key, table):
    """Truncated standard normal of a 32-bit ray key (an int, or an int64 tensor); `table` is
    NORMAL_TABLE (an array, or a float64 tensor on the key's device).

    The interpolation weight is applied as an integer times 2^-10 after the multiplication, not as a
    float fraction before it: the same number (a power-of-two scale is exact), and the same type
    promotion for an int64 tensor as for a scalar."""
    h = key >> 8
    i = h >> FRACTION_BITS
    lo = table[i]
    return lo + (table[i + 1] - lo) * (h & ((1 << FRACTION_BITS) - 1)) * (1.0 / (1 << FRACTION_BITS))


def dropped(draw, dropout_prob):
    """Whether a return is lost, from its ray's `uniform(key, DROPOUT_STREAM)` (a float or float64 tensor)."""
    return draw < dropout_prob
