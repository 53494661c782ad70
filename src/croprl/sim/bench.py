"""`croprl bench`: environment steps per second, peak memory, and Embree's scan rate in the same run.

The env step is everything training pays for: LiDAR + row map + dynamics + reward + resets, on fields
mixing straight rows and f = 2.6 rad/m, training-style starts, in the `default` world. The actions come
from a noisy row-following controller reading the true pose (a stand-in for a policy in training:
most episodes run on, some end in collisions and resets).

The peer is Intel Embree (embreex, 2 threads) casting the same 7200 rays per scan, from the same poses,
against the same fields tiled into one scene: each environment's stalks (32-sided prisms with caps),
leaves and ground inside the region its row map can see (the same exact culling croprl's step uses,
see `croprl.sim.lidar`), so both produce what the row map needs. ratio = env steps/s at 1024 / Embree scans/s.
Both timings are the best of 3 repetitions in the same run.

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

import numpy as np
import torch

from croprl.sim import field as F
from croprl.sim.env import CropRowEnv
from croprl.sim.lidar import cull_box, ray_directions, sensor_poses
from croprl.world.field import FieldConfig

REPEATS = 3  # timings are the best of this many repetitions
BENCH_FIELDS = (FieldConfig(amplitude=0.0), FieldConfig(frequency=2.6, amplitude=0.20))


def row_following_actions(env: CropRowEnv, generator: torch.Generator, noise: float = 0.3) -> torch.Tensor:
    """A proportional controller on the true lateral offset and heading error, plus Gaussian noise."""
    state = env.get_observations()["privileged"]
    lateral, heading = state[:, 0], state[:, 1]
    action = -2.0 * lateral - 1.5 * heading + noise * torch.randn(env.num_envs, generator=generator)
    return action.clamp(-1, 1)[:, None]


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def time_env(num_envs: int, steps: int, seed: int = 0):
    env = CropRowEnv(num_envs=num_envs, fields=BENCH_FIELDS, seed=seed)
    g = torch.Generator().manual_seed(seed)
    for _ in range(3):  # warm-up (compiled kernels are cached on disk)
        env.step(row_following_actions(env, g))
    resets, best = 0, float("inf")
    for _ in range(REPEATS):  # best of several: this machine is shared and noisy
        start = time.perf_counter()
        for _ in range(steps):
            _, _, dones, _ = env.step(row_following_actions(env, g))
            resets += int(dones.sum())
        best = min(best, time.perf_counter() - start)
    return num_envs * steps / best, resets / (num_envs * steps * REPEATS), env


def embree_scan_rate(env: CropRowEnv, sides: int = 32, tile: float = 50.0) -> dict:
    """Scans/s of Embree on the env's fields and current poses (culled to the row-map region)."""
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
        directions.append(d)
        origins.append(np.tile([0.0, e * tile, cfg.mount_height], (len(d), 1)))
    build = time.perf_counter()
    scene = EmbreeScene(np.concatenate(parts))
    origins, directions = np.concatenate(origins), np.concatenate(directions)
    scene.ranges(origins[:72000], directions[:72000])  # warm-up
    build = time.perf_counter() - build
    elapsed = float("inf")
    for _ in range(REPEATS):  # best of several, as for the env
        start = time.perf_counter()
        scene.ranges(origins, directions, threads=2)
        elapsed = min(elapsed, time.perf_counter() - start)
    return {"scans_per_s": env.num_envs / elapsed, "triangles": scene.num_triangles, "build_s": build}


def full_scan_rate(num_envs: int = 64) -> float:
    """croprl's full 100 m scans (every point, as the no-downsampling setting and `croprl scan` use)."""
    env = CropRowEnv(num_envs=num_envs, fields=BENCH_FIELDS)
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
) -> dict:
    torch.set_num_threads(2)
    out = print if not as_json else (lambda *a, **k: print(*a, file=sys.stderr, **k))
    out(f"croprl bench: default world, fields straight + f=2.6 rad/m, {os.cpu_count()} CPUs, "
        "Numba kernel threads 2, PyTorch threads 2 (the env step holds PyTorch to 1 of them)")
    result = {"env_steps_per_s": {}, "reset_fraction": {}, "peak_rss_mb": {}}
    env_peer = None
    for n in sizes:
        n_steps = steps or max(5, 10_000 // n)
        rate, reset_fraction, env = time_env(n, n_steps)
        result["env_steps_per_s"][str(n)] = round(rate, 1)
        result["reset_fraction"][str(n)] = round(reset_fraction, 4)
        result["peak_rss_mb"][str(n)] = round(peak_rss_mb(), 1)
        out(
            f"  {n:5d} envs: {rate:9.0f} env steps/s  ({n_steps} steps, {100 * reset_fraction:.2f} % of steps reset, "
            f"peak RSS {peak_rss_mb():.0f} MB)"
        )
        if n == peer_envs:
            env_peer = env
        else:
            del env
    if env_peer is None:
        _, _, env_peer = time_env(peer_envs, 3)
    embree = embree_scan_rate(env_peer)
    result["embree_scans_per_s"] = round(embree["scans_per_s"], 1)
    result["embree_triangles"] = embree["triangles"]
    result["ratio"] = round(result["env_steps_per_s"].get(str(peer_envs), float("nan")) / embree["scans_per_s"], 2)
    result["full_scans_per_s_64"] = round(full_scan_rate(), 1)
    result["peak_memory_mb"] = round(peak_rss_mb(), 1)
    out(
        f"  Embree (2 threads, {embree['triangles'] / 1e6:.1f} M triangles, {peer_envs} scans): "
        f"{embree['scans_per_s']:.0f} scans/s"
    )
    out(f"  ratio env steps/s at {peer_envs} / Embree scans/s: {result['ratio']:.2f}  (target >= 15 at 1024)")
    out(f"  full 100 m scans (all points, 64 envs): {result['full_scans_per_s_64']:.0f} scans/s")
    out(f"  peak memory (RSS): {result['peak_memory_mb']:.0f} MB")
    update = result["update_ms"] = update_times(update_steps)
    out(f"  PPO update, one cpu-preset mini-batch (median of {update_steps}), PyTorch threads 1 / 2:")
    for load, label in (("idle", "idle machine"), ("busy", "beside one busy process")):
        out(f"    {label:24s} {update[load]['1']:6.1f} / {update[load]['2']:6.1f} ms")
    if as_json:
        print(json.dumps(result))
    return result
