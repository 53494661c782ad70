"""Counter-based random numbers: the same (key, counter) gives the same number on any device.

A field must be a pure function of its parameters and seed, for any row length, without storing
its plants; sensor noise must not depend on which rays a caster happened to skip. Both draw their
randomness from `lowbias32` (C. Wellons' 32-bit integer hash) of a key chain, implemented twice with
bit-identical results: scalar functions compiled by Numba for the CPU kernels and vectorized PyTorch
functions (int64 arithmetic masked to 32 bits) for the batched and CUDA paths.
"""

from __future__ import annotations

from croprl._jit import njit

MASK32 = 0xFFFFFFFF
GOLDEN = 0x9E3779B9
INV_2_24 = 1.0 / 16777216.0


@njit
def lowbias32(x):
    x = x & MASK32
    x ^= x >> 16
    x = (x * 0x7FEB352D) & MASK32
    x ^= x >> 15
    x = (x * 0x846CA68B) & MASK32
    x ^= x >> 16
    return x


@njit
def combine(key, value):
    """Hash of a key chained with one more counter value (value may be negative)."""
    return lowbias32(key ^ ((value * GOLDEN + 0x632BE5AB) & MASK32))


@njit
def uniform(key, stream):
    """U[0, 1) from the top 24 bits of hash(key, stream): exact in float32 and float64."""
    return (combine(key, stream) >> 8) * INV_2_24


def torch_lowbias32(x):
    # in place on the one new tensor `x & MASK32` makes: the plant tables hash ~20 times a step
    x = x & MASK32
    x ^= x >> 16
    x.mul_(0x7FEB352D).bitwise_and_(MASK32)
    x ^= x >> 15
    x.mul_(0x846CA68B).bitwise_and_(MASK32)
    x ^= x >> 16
    return x


def torch_combine(key, value):
    return torch_lowbias32(key ^ ((value * GOLDEN + 0x632BE5AB) & MASK32))


def torch_uniform(key, stream: int):
    """Vectorized `uniform` on int64 tensors; returns float64."""
    return (torch_combine(key, stream) >> 8).double() * INV_2_24
