"""`croprl bench`: environment steps per second, peak memory, and Embree's scan rate in the same run.

The env step is everything training pays for: LiDAR + row map + dynamics + reward + resets, on fields
mixing straight rows and f = 2.6 rad/m, training-style starts, in the `default` world; with
`sensor` (`croprl bench --sensor os1-128`) another built-in LiDAR of croprl.world.sensors replaces its
VLP-16 there, mount and dropout kept, the row map reading that sensor's channels in the band. The actions come
from a noisy row-following controller reading the true pose (a stand-in for a policy in training:
most episodes run on, some end in collisions and resets).

The peer is Intel Embree (embreex, 2 threads) casting the same rays per scan (the VLP-16's 7200: 1800
columns x the 4 channels in the band; those of a hidden sector left out), from the same poses,
against the same fields tiled into one scene: each environment's stalks (32-sided prisms with caps),
leaves and ground inside the region its row map can see (the same exact culling croprl's step uses,
see `croprl.sim.lidar`), so both produce what the row map needs.

Each figure is the median of REPEATS timings, printed with their spread (min-max). An env timing is
`steps_per_timing` steps (40 at 1024 environments, about 2-3 s: a burst of load on a shared machine
moves 9 steps' figure by 15 % and 40 steps' by a few); at the peer size (1024) the env and Embree are
timed in turn (env, Embree, env, Embree, env, Embree), so that both see the same machine, and
ratio = median env steps/s / median Embree scans/s (each pair's own ratio is in the JSON). The whole
bench takes about 2 minutes on an idle 2-core machine, most of it building Embree's scene.

Then the PPO update, the other half of training: one mini-batch's forward, backward and Adam step of
the `cpu` preset's actor and critic (1536 samples of 3 x 30 x 30 row maps), at 1 and at 2 PyTorch
threads, on the idle machine and beside one busy process the bench starts itself (a Python loop,
killed after): what the `torch_threads: auto` choice rests on (croprl.sim.threads).
"""

from __future__ import annotations

import json
import math
import os
import resource
import subprocess
import sys
import time
from dataclasses import replace

import numpy as np
import torch

from croprl.sim import field as F
from croprl.sim.env import CropRowEnv
from croprl.sim.lidar import cull_box, ray_directions, sensor_poses
from croprl.sim.lidar.pattern import visible_points
from croprl.world import WorldConfig, make_world
from croprl.world.field import FieldConfig
from croprl.world.lidar import LidarConfig

REPEATS = 3  # timings of each figure: their median is the figure, their min-max its spread
ENV_STEPS_PER_TIMING = 40_960  # env steps in one env timing: 40 steps at 1024 environments
MAX_STEPS = 60  # steps in one timing at most: warm-up + REPEATS timings stay inside one 200-step episode
WARM_UP = 3  # steps before any timing (compiled kernels load from Numba's disk cache, cull tables fill)
BENCH_FIELDS = (FieldConfig(amplitude=0.0), FieldConfig(frequency=2.6, amplitude=0.20))
DEFAULT_SENSOR = "vlp-16"  # the `default` world's own


def bench_world(sensor: str = DEFAULT_SENSOR) -> WorldConfig:
    """The `default` world with the built-in LiDAR `sensor` (its own, unchanged, for the VLP-16); an
    unknown name is a SettingError naming lidar.model."""
    world = make_world("default")
    if sensor == DEFAULT_SENSOR:
        return world
    lidar = world.lidar
    model = LidarConfig(model=sensor, mount_height=lidar.mount_height, dropout_prob=lidar.dropout_prob)
    return replace(world, lidar=model)


def row_following_actions(env: CropRowEnv, generator: torch.Generator, noise: float = 0.3) -> torch.Tensor:
    """A proportional controller on the true lateral offset and heading error, plus Gaussian noise."""
    state = env.get_observations()["privileged"]
    lateral, heading = state[:, 0], state[:, 1]
    draw = torch.randn(env.num_envs, generator=generator).to(state.device)  # the CPU stream on any device
    action = -2.0 * lateral - 1.5 * heading + noise * draw
    return action.clamp(-1, 1)[:, None]


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def steps_per_timing(num_envs: int) -> int:
    """Steps in one env timing at `num_envs` environments: about ENV_STEPS_PER_TIMING env steps."""
    return min(MAX_STEPS, max(5, ENV_STEPS_PER_TIMING // num_envs))


class EnvTimer:
    """A bench env, warmed up, and what its timings have seen (env steps, resets)."""

    def __init__(self, num_envs: int, seed: int = 0, device: str = "cpu", world: WorldConfig | None = None):
        world = world if world is not None else bench_world()
        self.env = CropRowEnv(num_envs=num_envs, fields=BENCH_FIELDS, seed=seed, device=device, world=world)
        self.generator = torch.Generator().manual_seed(seed)
        for _ in range(WARM_UP):
            self.env.step(row_following_actions(self.env, self.generator))
        self.env_steps = self.resets = 0

    def time(self, steps: int) -> float:
        """Env steps/s over the next `steps` steps."""
        env, elapsed, resets = self.env, 0.0, 0
        for _ in range(steps):
            actions = row_following_actions(env, self.generator)  # the stand-in policy is not timed
            self._synchronize()
            start = time.perf_counter()
            _, _, dones, _ = env.step(actions)
            self._synchronize()  # a CUDA step returns before its kernels end: time them, not their launch
            elapsed += time.perf_counter() - start
            resets += int(dones.sum())
        self.env_steps += env.num_envs * steps
        self.resets += resets
        return env.num_envs * steps / elapsed

    def _synchronize(self) -> None:
        if self.env.device.type == "cuda":
            torch.cuda.synchronize(self.env.device)

    @property
    def reset_fraction(self) -> float:
        return self.resets / max(self.env_steps, 1)


def spread(values: list[float]) -> dict:
    """The median of timings and their spread: min, max, and (max - min) / median."""
    median = float(np.median(values))
    return {"median": median, "min": min(values), "max": max(values), "range": (max(values) - min(values)) / median}


class EmbreePeer:
    """Embree's scene of an env's fields around its current poses (culled to the row-map region), and
    the rays of one scan of every environment from there."""

    def __init__(self, env: CropRowEnv, sides: int = 32, tile: float = 50.0):
        start = time.perf_counter()
        self.num_scans = env.num_envs
        self.scene, self.origins, self.directions = self._build(env, sides, tile)
        self.triangles = self.scene.num_triangles
        self.build_s = time.perf_counter() - start

    @staticmethod
    def _build(env: CropRowEnv, sides: int, tile: float):
        from croprl.sim.embree_reference import (
            EmbreeScene,
            ground_triangles,
            leaf_triangles,
            stalk_triangles,
        )

        cfg = env.lidar.cfg
        box = cull_box(cfg, env.world.row_map)
        sensors = sensor_poses(env.pose, cfg).numpy()
        extent = F.max_plant_extent(list(env.fields))
        parts, origins, directions = [], [], []
        visible = visible_points(cfg)
        half = math.hypot(max(abs(box[0]), abs(box[1])), max(abs(box[2]), abs(box[3]))) + extent
        for e in range(env.num_envs):
            sx, sy, yaw = sensors[e]
            geometry = F.plants_in_box(env.params[e : e + 1], env.seeds[e : e + 1], sx - half, sx + half)
            offset = np.array([-sx, -sy + e * tile])
            near = (geometry["x"] - sx).abs().le(half) & (geometry["y"] - sy).abs().le(half)
            parts.append(
                stalk_triangles(
                    geometry["x"][near].numpy() + offset[0],
                    geometry["y"][near].numpy() + offset[1],
                    geometry["radius"][near].numpy(),
                    geometry["height"][near].numpy(),
                    sides,
                )
            )
            corners = geometry["leaf_corners"].numpy()
            if len(corners):
                corners = corners + np.array([offset[0], offset[1], 0.0])
                keep = np.abs(corners[:, :, :2].mean(axis=1) - [0.0, e * tile]).max(axis=1) <= half
                parts.append(leaf_triangles(corners[keep]))
            parts.append(ground_triangles(-tile / 2, tile / 2, e * tile - tile / 2, e * tile + tile / 2))
            d = ray_directions(cfg, float(yaw))
            if not visible.all():  # a hidden sector's rays return nothing: croprl does not cast them either
                d = d[visible]
            directions.append(d)
            origins.append(np.tile([0.0, e * tile, cfg.mount_height], (len(d), 1)))
        scene = EmbreeScene(np.concatenate(parts))
        origins, directions = np.concatenate(origins), np.concatenate(directions)
        scene.ranges(origins[:72000], directions[:72000])  # warm-up
        return scene, origins, directions

    def time(self) -> float:
        """Scans/s of one cast of every scan's rays (2 threads)."""
        start = time.perf_counter()
        self.scene.ranges(self.origins, self.directions, threads=2)
        return self.num_scans / (time.perf_counter() - start)


def full_scan_rate(num_envs: int = 64, world: WorldConfig | None = None) -> float:
    """croprl's full-range scans (every point of the channels in the band, as the no-downsampling
    setting uses)."""
    env = CropRowEnv(num_envs=num_envs, fields=BENCH_FIELDS, world=world if world is not None else bench_world())
    keys = torch.arange(num_envs)
    env.lidar.update(env.params[:2], env.seeds[:2], env.pose[:2], keys[:2], points=True)
    start = time.perf_counter()
    env.lidar.update(env.params, env.seeds, env.pose, keys, points=True)
    return num_envs / (time.perf_counter() - start)


def update_ms(threads: int, steps: int = 20, preset: str = "cpu") -> float:
    """Median ms of one PPO mini-batch step of `preset`'s networks at `threads` PyTorch threads."""
    from croprl.learn import presets

    cfg = presets.PRESETS[preset]
    batch = cfg["env"]["num_envs"] * cfg["num_steps_per_env"] // cfg["algorithm"]["num_mini_batches"]
    obs = cfg["env"]["history"] * 30 * 30
    critic_in = 10 if cfg["critic"]["observation"] == "privileged" else obs

    def mlp(inputs: int, dims: list[int]) -> torch.nn.Sequential:
        layers, width = [], inputs
        for d in dims:
            layers += [torch.nn.Linear(width, d), torch.nn.ELU()]
            width = d
        return torch.nn.Sequential(*layers, torch.nn.Linear(width, 1))

    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        g = torch.Generator().manual_seed(0)
        actor, critic = mlp(obs, cfg["actor"]["hidden_dims"]), mlp(critic_in, cfg["critic"]["hidden_dims"])
        optimizer = torch.optim.Adam([*actor.parameters(), *critic.parameters()], lr=1e-3)
        x, privileged = torch.randn(batch, obs, generator=g), torch.randn(batch, critic_in, generator=g)
        times = []
        for i in range(steps + 3):  # 3 warm-up steps
            start = time.perf_counter()
            loss = actor(x).square().mean() + critic(privileged).square().mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            if i >= 3:
                times.append(time.perf_counter() - start)
        return 1000.0 * float(np.median(times))
    finally:
        torch.set_num_threads(previous)


def update_times(steps: int = 20) -> dict:
    """{"idle"|"busy": {"1"|"2": ms}}: the update at 1 and 2 threads, alone and beside a busy process."""
    out = {"idle": {}, "busy": {}}
    for threads in (1, 2):
        out["idle"][str(threads)] = round(update_ms(threads, steps), 1)
    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(0.5)  # let the scheduler give it its core
        for threads in (1, 2):
            out["busy"][str(threads)] = round(update_ms(threads, steps), 1)
    finally:
        busy.kill()
        busy.wait()
    return out


def run(
    sizes=(256, 1024, 4096),
    as_json: bool = False,
    steps: int | None = None,
    peer_envs: int = 1024,
    update_steps: int = 20,
    device: str = "cpu",
    sensor: str = DEFAULT_SENSOR,
) -> dict:
    world = bench_world(sensor)
    torch.set_num_threads(2)
    out = print if not as_json else (lambda *a, **k: print(*a, file=sys.stderr, **k))
    lidar = world.lidar
    out(f"croprl bench on {device}: default world, sensor {sensor} ({len(lidar.rings)} channels in the band "
        f"{lidar.band_deg} deg x {lidar.columns} columns), fields straight + f=2.6 rad/m, {os.cpu_count()} CPUs, "
        "Numba kernel threads 2, PyTorch threads 2 (the env step holds PyTorch to 1 of them)")
    started = time.perf_counter()
    result = {"device": device, "sensor": sensor, "rays_per_scan": int(visible_points(lidar).sum()),
              "repeats": REPEATS, "env_steps_per_s": {}, "env_steps_per_s_range": {},
              "steps_per_timing": {}, "reset_fraction": {}, "peak_rss_mb": {}}  # fmt: skip

    def record(n: int, n_steps: int, rates: list[float], timer: EnvTimer) -> None:
        rate = spread(rates)
        result["env_steps_per_s"][str(n)] = round(rate["median"], 1)
        result["env_steps_per_s_range"][str(n)] = [round(rate["min"], 1), round(rate["max"], 1)]
        result["steps_per_timing"][str(n)] = n_steps
        result["reset_fraction"][str(n)] = round(timer.reset_fraction, 4)
        out(
            f"  {n:5d} envs: {rate['median']:9.0f} env steps/s  (median of {REPEATS} x {n_steps} steps, min-max "
            f"{rate['min']:.0f}-{rate['max']:.0f}, range {100 * rate['range']:.1f} %; "
            f"{100 * timer.reset_fraction:.2f} % of steps reset, peak RSS {result['peak_rss_mb'][str(n)]:.0f} MB)"
        )

    peer = None
    for n in sizes:
        timer = EnvTimer(n, device=device, world=world)
        result["peak_rss_mb"][str(n)] = round(peak_rss_mb(), 1)
        if n == peer_envs:
            peer = timer  # timed below, in turn with Embree
            continue
        n_steps = steps or steps_per_timing(n)
        record(n, n_steps, [timer.time(n_steps) for _ in range(REPEATS)], timer)
        del timer
    if peer is None:
        peer = EnvTimer(peer_envs, device=device, world=world)
    # Embree reads the fields and poses on the CPU
    embree = EmbreePeer(peer.env if device == "cpu" else EnvTimer(peer_envs, world=world).env)
    n_steps = steps or steps_per_timing(peer_envs)
    env_rates, embree_rates = [], []
    for _ in range(REPEATS):  # in turn: both see the same machine
        env_rates.append(peer.time(n_steps))
        embree_rates.append(embree.time())
    record(peer_envs, n_steps, env_rates, peer)
    scans = spread(embree_rates)
    result["embree_scans_per_s"] = round(scans["median"], 1)
    result["embree_scans_per_s_range"] = [round(scans["min"], 1), round(scans["max"], 1)]
    result["embree_triangles"] = embree.triangles
    result["embree_build_s"] = round(embree.build_s, 1)
    result["ratio"] = round(float(np.median(env_rates)) / scans["median"], 2)
    result["ratio_pairs"] = [round(e / s, 2) for e, s in zip(env_rates, embree_rates, strict=True)]
    del embree, peer  # the scene holds gigabytes
    result["full_scans_per_s_64"] = round(full_scan_rate(world=world), 1)
    result["peak_memory_mb"] = round(peak_rss_mb(), 1)
    if device != "cpu":
        result["peak_gpu_memory_mb"] = round(torch.cuda.max_memory_allocated(device) / 2**20, 1)
    out(
        f"  Embree (2 threads, {result['embree_triangles'] / 1e6:.1f} M triangles, {peer_envs} scans, scene built "
        f"in {result['embree_build_s']:.0f} s): {scans['median']:.0f} scans/s  (median of {REPEATS}, min-max "
        f"{scans['min']:.0f}-{scans['max']:.0f}, range {100 * scans['range']:.1f} %)"
    )
    pairs = ", ".join(f"{r:.2f}" for r in result["ratio_pairs"])
    out(f"  ratio, median env steps/s at {peer_envs} / median Embree scans/s: {result['ratio']:.2f}  "
        f"(each pair, timed in turn: {pairs}; target >= 20 at 1024)")
    out(f"  full {lidar.max_range:g} m scans (all points, 64 envs): {result['full_scans_per_s_64']:.0f} scans/s")
    out(f"  peak memory (RSS): {result['peak_memory_mb']:.0f} MB")
    update = result["update_ms"] = update_times(update_steps)
    out(f"  PPO update, one cpu-preset mini-batch (median of {update_steps}), PyTorch threads 1 / 2:")
    for load, label in (("idle", "idle machine"), ("busy", "beside one busy process")):
        out(f"    {label:24s} {update[load]['1']:6.1f} / {update[load]['2']:6.1f} ms")
    result["bench_s"] = round(time.perf_counter() - started, 1)
    out(f"  bench time: {result['bench_s']:.0f} s")
    if as_json:
        print(json.dumps(result))
    return result
