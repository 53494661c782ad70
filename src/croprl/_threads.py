"""PyTorch's intra-op thread count, held for a block of work and then given back."""

from __future__ import annotations

from contextlib import contextmanager

import torch


@contextmanager
def torch_threads(count: int):
    """Run the block with PyTorch's intra-op pool at `count` threads; restore the caller's setting after.

    Where compiled kernels (Numba) or MuJoCo's threads already keep every core busy, PyTorch's small
    ops between them only contend with a pool of their own: one thread is faster (docs/simulator.md)."""
    previous = torch.get_num_threads()
    torch.set_num_threads(count)
    try:
        yield
    finally:
        torch.set_num_threads(previous)
