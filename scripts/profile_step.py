"""Where one env step's time goes: the bench's env (default world, straight + f = 2.6 rad/m fields,
training starts, the noisy row follower) profiled phase by phase.

    .venv/bin/python scripts/profile_step.py                  # 1024 envs, 30 steps a timing, 3 timings
    .venv/bin/python scripts/profile_step.py --envs 4096 --steps 20 --top 25

Plain timings and profiled ones take turns (--repeats of each, --steps steps each):
- the whole step's wall time (`CropRowEnv.step`, no profiler), and within it the LiDAR kernel call's
  (`kernels.cast_kernel`, timed where `Lidar.update` calls it) wall and CPU time (every thread's), and
  the main thread's CPU time outside the kernel: the PyTorch side of the step runs there, at one thread.
  CPU times hold steadier than wall times on a shared machine; each is the median (min-max) of the repeats;
- the phase tree: cProfile's time under each function called from the step, down to --depth levels
  (so it follows whatever phases the step has), as ms a step and a share of the step. cProfile adds a
  little to every Python call (a few hundred a step), so read its shares more than its milliseconds;
  and it keeps a callee's time per calling function, not per path, so a function called from two
  phases (nearby_plants: the physics and the start draws) shows its callees' time from both under each.

Then, with --top N, cProfile's N functions by own time.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import resource
import statistics
import time

import torch

from croprl.learn.bench import BENCH_FIELDS, row_following_actions
from croprl.sim.env import CropRowEnv
from croprl.sim.lidar import kernels

ROOT = "_step"  # the step's body, under CropRowEnv.step's thread guard
MIN_SHARE = 0.005  # phases below this share of the step are summed into "other"


class KernelClock:
    """Times every call of the LiDAR kernel (`kernels.cast_kernel`, which `Lidar.update` looks up at
    each call) while installed: its wall time, the process's CPU time in it (every thread's), and the
    main thread's CPU time in it (the rest of the main thread's time is the step outside the kernel)."""

    def __init__(self):
        self.wall = self.cpu = self.main_cpu = 0.0
        self._kernel = kernels.cast_kernel

    def __enter__(self):
        def timed(*args):
            wall, cpu, main_cpu = time.perf_counter(), time.process_time(), time.thread_time()
            try:
                return self._kernel(*args)
            finally:
                self.wall += time.perf_counter() - wall
                self.cpu += time.process_time() - cpu
                self.main_cpu += time.thread_time() - main_cpu

        kernels.cast_kernel = timed
        return self

    def __exit__(self, *exc):
        kernels.cast_kernel = self._kernel


def timed_steps(env: CropRowEnv, actions: list[torch.Tensor]) -> dict:
    """Seconds a step over `actions`: wall; the kernel's wall and CPU (all threads); the main thread's
    CPU outside the kernel (the PyTorch side runs there, at one thread)."""
    with KernelClock() as clock:
        before = resource.getrusage(resource.RUSAGE_SELF)
        wall, main_cpu = time.perf_counter(), time.thread_time()
        for a in actions:
            env.step(a)
        wall, main_cpu = time.perf_counter() - wall, time.thread_time() - main_cpu
        after = resource.getrusage(resource.RUSAGE_SELF)
    n = len(actions)
    return {"step": wall / n, "kernel": clock.wall / n, "kernel_cpu": clock.cpu / n,
            "outside_cpu": (main_cpu - clock.main_cpu) / n, "system_cpu": (after.ru_stime - before.ru_stime) / n,
            "page_faults": (after.ru_minflt - before.ru_minflt) / n}  # fmt: skip


def label(key: tuple) -> str:
    path, line, name = key
    if path == "~":  # a built-in
        return name.strip("<>")
    module = path.split("/src/")[-1].removesuffix(".py").replace("/", ".") if "/src/" in path else path
    return f"{module}.{name}"


def phase_tree(stats: pstats.Stats, steps: int, depth: int) -> list[tuple[int, str, float]]:
    """(level, label, seconds a step) under ROOT: each function's time spent below its caller."""
    table = stats.stats  # {key: (primitive calls, calls, own time, cumulative time, {caller: (...)})}
    callees: dict[tuple, list[tuple[tuple, float]]] = {}
    for key, (_, _, _, _, callers) in table.items():
        for caller, (_, _, _, cumulative) in callers.items():
            callees.setdefault(caller, []).append((key, cumulative))
    roots = [key for key in table if key[2] == ROOT]
    if not roots:
        raise SystemExit(f"profile_step: no {ROOT} in the profile; has CropRowEnv.step changed?")
    root = roots[0]
    total = table[root][3]
    rows = [(0, "step", total / steps)]

    def walk(key: tuple, level: int, inclusive: float) -> None:
        children = sorted(callees.get(key, []), key=lambda kv: -kv[1])
        shown = 0.0
        for child, seconds in children:
            if seconds / total < MIN_SHARE:
                continue
            rows.append((level, label(child), seconds / steps))
            shown += seconds
            if level < depth:
                walk(child, level + 1, seconds)
        rest = inclusive - shown
        if children and rest / total >= MIN_SHARE:
            rows.append((level, "(own time and smaller calls)", rest / steps))

    walk(root, 1, total)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", type=int, default=1024)
    parser.add_argument("--steps", type=int, default=30, help="steps a timing (keep 5 + 2 repeats steps < 200)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--depth", type=int, default=3, help="levels of the phase tree")
    parser.add_argument("--top", type=int, default=0, help="also print cProfile's N functions by own time")
    args = parser.parse_args()
    torch.set_num_threads(2)  # as the bench: the step itself holds PyTorch to one thread
    env = CropRowEnv(num_envs=args.envs, fields=BENCH_FIELDS, seed=0)
    generator = torch.Generator().manual_seed(0)
    for _ in range(5):  # warm-up: compiled kernels load, cull-box tables fill
        env.step(row_following_actions(env, generator))
    profile = cProfile.Profile()
    timings, profiled = [], 0
    for _ in range(args.repeats):  # a plain timing, then a profiled one, in turn
        timings.append(timed_steps(env, [row_following_actions(env, generator) for _ in range(args.steps)]))
        actions = [row_following_actions(env, generator) for _ in range(args.steps)]
        profile.enable()
        for a in actions:
            env.step(a)
        profile.disable()
        profiled += len(actions)
    median = {name: statistics.median(t[name] for t in timings) for name in timings[0]}
    spread = {name: (min(t[name] for t in timings), max(t[name] for t in timings)) for name in timings[0]}
    print(f"profile_step: {env.world.name} world, fields straight + f=2.6 rad/m, {args.envs} envs, "
          f"{args.steps} steps a timing, median of {args.repeats} (min-max), ms a step")
    lines = (
        ("step", f"whole step (wall; {args.envs / median['step']:,.0f} env steps/s)"),
        ("kernel", "LiDAR kernel call (wall)"),
        ("kernel_cpu", "LiDAR kernel call (CPU, all threads)"),
        ("outside_cpu", "outside the kernel (main thread CPU)"),
        ("system_cpu", "system CPU (page faults and other kernel work)"),
    )
    for name, text in lines:
        lo, hi = spread[name]
        print(f"  {text:52s} {1e3 * median[name]:7.1f}  ({1e3 * lo:.1f}-{1e3 * hi:.1f})")
    lo, hi = spread["page_faults"]
    print(f"  {'page faults a step':52s} {median['page_faults']:7.0f}  ({lo:.0f}-{hi:.0f})")
    outside = median["step"] - median["kernel"]
    print(f"  {'outside the kernel (wall: step - kernel)':52s} {1e3 * outside:7.1f}  "
          f"({100 * outside / median['step']:.0f} % of the step)")
    stats = pstats.Stats(profile)
    rows = phase_tree(stats, profiled, args.depth)
    total = rows[0][2]
    print(f"  phases (cProfile, {profiled} steps; ms a step, share of the profiled step):")
    for level, name, seconds in rows:
        print(f"    {'  ' * level}{name:{60 - 2 * level}s} {1e3 * seconds:8.2f} ms {100 * seconds / total:5.1f} %")
    if args.top:
        print(f"  top {args.top} functions by own time (ms a step):")
        own = sorted(stats.stats.items(), key=lambda kv: -kv[1][2])[: args.top]
        for key, (_, calls, own_s, _, _) in own:
            print(f"    {label(key):64s} {1e3 * own_s / profiled:8.2f} ms  {calls / profiled:6.1f} calls")


if __name__ == "__main__":
    main()
