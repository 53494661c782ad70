"""PyTorch's intra-op thread pool: how many threads training gives it, and a block held at a count.

Why training defaults to one PyTorch thread on a small machine: PyTorch's pool splits each op across
its threads and waits at a barrier for all of them. When another process takes a core, the OS parks
one of the two threads and every op of the PPO update waits for it. Measured on a 2-core machine (an
MLP forward, backward and Adam step on 1536 x 2700, the `cpu` preset's mini-batch; `croprl bench`
prints the same): 56 ms at 2 threads and 80 ms at 1 when the machine is idle, but 179 ms at 2 and 79 ms
at 1 beside one busy process (OMP_WAIT_POLICY=PASSIVE: 108 ms). Two threads save a third of the update
on an idle machine and cost more than twice that on a shared one (a laptop with a browser, CI, a
server), so on few cores the default is one. docs/training.md has the training throughput both ways.
"""

from __future__ import annotations

import os
from contextlib import contextmanager

import torch

AUTO = "auto"
FEW_CORES = 2  # at most this many usable cores: one PyTorch thread (measured, above)
MAX_AUTO_THREADS = 8


def usable_cores() -> int:
    """The cores this process may run on (a container's or taskset's limit, not the machine's count)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - macOS, Windows
        return os.cpu_count() or 1


def choose_torch_threads(setting: int | str = AUTO, cores: int | None = None) -> tuple[int, str]:
    """The PyTorch thread count for training and why: `setting` is a count, or "auto".

    "auto" is one thread on up to FEW_CORES usable cores; on more, all but one core (at most
    MAX_AUTO_THREADS), which leaves a core to whatever else runs there. The count is fixed for the
    whole run, never re-chosen from timings: results are bit-identical only for one thread count, and a
    run's config records the count it used."""
    if setting != AUTO:
        return int(setting), "set in the config"
    cores = usable_cores() if cores is None else cores
    if cores <= FEW_CORES:
        return 1, f"auto: {cores} usable core(s); a second PyTorch thread stalls whenever another process runs"
    count = min(cores - 1, MAX_AUTO_THREADS)
    return count, f"auto: {cores} usable cores, one left to other processes"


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
