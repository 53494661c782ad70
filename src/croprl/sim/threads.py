"""PyTorch's intra-op thread pool: how many threads the PPO update gets, and a block held at a count.

PyTorch's pool splits each op across its threads and waits at a barrier for all of them. When another
process takes a core, the OS parks one of them and every op waits for it. Measured on a 2-core machine
(`croprl train`, the `cpu` preset; docs/training.md): the PPO update took 0.90 s an iteration at 2
threads and 1.48 s at 1 on the idle machine, but 3.68 s at 2 beside one busy process, where one thread
stays near its idle time. No fixed count is right on both machines, and a laptop or CI is loaded now
and idle a minute later, so `torch_threads: auto` re-chooses the update's count as training goes, from
the update's own measured times (`UpdateThreads`). The rollout runs at one thread (its ops are small
and run between the caster's Numba kernels, which already use every core).

Training is bit-identical at 1 and 2 threads up to a rollout batch of BIT_IDENTICAL_BATCH samples (the
`cpu` preset's 80 iterations gave identical weights, and tests/test_train.py checks a run of 1536-sample
batches), so there the choice changes how fast a run goes, not what it learns. Past it (the paper
preset's 98,304) "auto" holds one count for the whole run. A number instead of "auto" holds the count
for every phase, as before.
"""

from __future__ import annotations

import os
import statistics
from collections import deque
from contextlib import contextmanager

import torch

AUTO = "auto"
MAX_THREADS = 8  # the most "auto" gives the update on a big machine
# PyTorch splits a reduction across its threads only past this many elements (its grain size): below
# it a mean is the same sum at any count, above it the last bits differ (the paper preset's advantage
# normalization over 4096 x 24 samples does). Up to this rollout batch "auto" may re-choose the count
BIT_IDENTICAL_BATCH = 32768
PROBE_EVERY = 10  # iterations between two updates at the other count, to notice the load change


def usable_cores() -> int:
    """The cores this process may run on (a container's or taskset's limit, not the machine's count)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - macOS, Windows
        return os.cpu_count() or 1


class UpdateThreads:
    """PyTorch's thread count for each PPO update: fixed, or under "auto" the faster of one thread and
    all usable cores (at most MAX_THREADS) by the update's recent measured times, the other tried once
    every PROBE_EVERY updates. `rollout` is the count for everything else."""

    def __init__(
        self, setting: int | str = AUTO, cores: int | None = None, probe_every: int = PROBE_EVERY, batch: int = 0
    ):
        self.auto = setting == AUTO
        self.batch = batch  # samples an update reads (num_envs x num_steps_per_env)
        if self.auto:
            cores = usable_cores() if cores is None else cores
            self.candidates = (1,) if cores <= 1 else (1, min(cores, MAX_THREADS))
            if batch > BIT_IDENTICAL_BATCH:
                # a count re-chosen by the load would make the run's last bits depend on it: one fixed count,
                # one on few cores (a second stalls beside any other process), else all but one core
                self.candidates = (1,) if cores <= 2 else (min(cores - 1, MAX_THREADS),)
            self.rollout = 1
        else:
            self.candidates = (int(setting),)
            self.rollout = int(setting)
        self.probe_every = probe_every
        self.times = {count: deque(maxlen=3) for count in self.candidates}
        self.updates = 0
        self.current = self.best = self.candidates[-1]
        self.used = {count: 0 for count in self.candidates}  # updates run at each count

    @classmethod
    def for_run(cls, cfg: dict) -> UpdateThreads:
        """A run config's choice: its `torch_threads`, for its rollout batch."""
        return cls(cfg["torch_threads"], batch=cfg["env"]["num_envs"] * cfg["num_steps_per_env"])

    def next(self) -> int:
        """The count for the coming update."""
        untried = [count for count in self.candidates if not self.times[count]]
        if untried:
            return untried[0]
        self.best = min(self.candidates, key=lambda count: statistics.median(self.times[count]))
        if len(self.candidates) > 1 and self.updates % self.probe_every == self.probe_every - 1:
            return next(count for count in self.candidates if count != self.best)  # the load may have changed
        return self.best

    def record(self, count: int, seconds: float) -> None:
        if count != self.best and self.times[self.best] and seconds < statistics.median(self.times[self.best]):
            # a probe that beats the count in use: the load has changed, and its older times are stale
            self.times[count].clear()
        self.times[count].append(seconds)
        self.updates += 1
        self.used[count] += 1
        self.current = count

    def summary(self) -> dict:
        """What a run records of it (torch_threads.yaml): the setting and the updates run at each count."""
        return {"setting": AUTO if self.auto else self.rollout, "rollout": self.rollout,
                "updates_at": {count: used for count, used in self.used.items() if used}}

    def describe(self) -> str:
        if not self.auto:
            return f"PyTorch threads {self.rollout} (set in the config)"
        if len(self.candidates) == 1:
            why = "one usable core" if self.batch <= BIT_IDENTICAL_BATCH else (
                f"held for a batch of {self.batch} samples, past which counts differ in the last bits")
            return f"PyTorch threads {self.candidates[0]} for the update, 1 for the rollout (auto: {why})"
        return (
            f"PyTorch threads auto: the update at {' or '.join(map(str, self.candidates))}, re-chosen from its "
            f"measured times (the other tried every {self.probe_every} updates), the rollout at 1"
        )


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
