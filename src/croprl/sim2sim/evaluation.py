"""SPEC.md's evaluation protocol in MuJoCo: the same trials, controller calls and figures as
`croprl.evaluation.evaluate_fields`, with MuJoCo's robot and contacts in place of the batched simulator.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from croprl import field as F
from croprl.controllers import Observation
from croprl.evaluation import evaluation_env, summarize
from croprl.sim2sim._mujoco import require_mujoco
from croprl.sim2sim.model import RobotModelConfig
from croprl.sim2sim.rollout import MujocoRollout
from croprl.sim2sim.servo import ServoConfig
from croprl.world import WorldConfig


def evaluate_fields(
    controller,
    world: WorldConfig,
    fields: dict[str, F.FieldConfig],
    trials: int = 15,
    length: float = 100.0,
    seed: int = 0,
    history: int = 3,
    observation: str = "row_map",
    device: str = "cpu",
    record: bool = False,
    progress: Callable[[float, int], None] | None = None,
    model: RobotModelConfig | None = None,
    servo: ServoConfig | None = None,
    threads: int = 2,
) -> dict[str, dict]:
    """Every trial of every field in MuJoCo; {field name: {"trials", "summary"}} as
    `croprl.evaluation.evaluate_fields` returns for the same arguments (and "poses", "params",
    "seeds" with `record`). Trial t of field k is environment t * len(fields) + k, on the field seed
    and start the batched evaluation draws for the same `seed`. `model` and `servo` configure the
    MuJoCo robot and its embedded controller; `threads` step robots in parallel (MuJoCo releases
    the GIL)."""
    require_mujoco()
    env, names = evaluation_env(controller, world, fields, trials, length, seed, history, observation, device)
    sim = MujocoRollout(env, model=model, servo=servo, threads=threads)
    # the MuJoCo threads keep the cores busy: PyTorch's own intra-op threads would only contend
    # with them (a policy call took 6x longer with 2 than with 1 on the 2-core machine)
    torch_threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return _run(controller, sim, names, length, record, progress)
    finally:
        torch.set_num_threads(torch_threads)
        sim.close()


def _run(controller, sim: MujocoRollout, names: list[str], length: float, record: bool, progress) -> dict:
    env, n = sim.env, sim.num_envs
    is_controller = hasattr(controller, "reset")
    if is_controller:
        controller.reset(n, env.device)
    a, f = env.params[:, F.AMPLITUDE].cpu(), env.params[:, F.FREQUENCY].cpu()
    sum_sq = torch.zeros(n, dtype=torch.float64)
    max_dev = torch.zeros(n, dtype=torch.float64)
    samples = torch.zeros(n, dtype=torch.float64)
    poses = [sim.pose.clone()] if record else None
    cap, step = int(sim.time_cap.max()), 0
    report_every = max(1, cap // 20)
    while not bool(sim.finished.all()):
        active = ~sim.finished
        obs = sim.observations()
        with torch.inference_mode():
            actions = controller(_observation(sim, obs) if is_controller else obs)
        sim.step(actions)
        step += 1
        x, y = sim.pose[:, 0], sim.pose[:, 1]
        deviation = (y - a * torch.sin(f * x)).abs()
        sum_sq += torch.where(active, deviation**2, 0.0)
        max_dev = torch.where(active, torch.maximum(max_dev, deviation), max_dev)
        samples += active.double()
        if record:
            poses.append(torch.where(active[:, None], sim.pose, float("nan")))
        if progress is not None and step % report_every == 0:
            progress(step / cap, int((~sim.finished).sum()))
    per_env = {
        "success": sim.success.numpy(),
        "distance": sim.pose[:, 0].clamp(0.0, length).numpy(),
        "path_length": sim.path_length.numpy(),
        "time": (sim.episode_length_buf.double() * sim.dt).numpy(),
        "rms_lateral": torch.sqrt(sum_sq / samples.clamp_min(1)).numpy(),
        "max_lateral": max_dev.numpy(),
    }
    results = {}
    for k, name in enumerate(names):
        trial = {key: values[k :: len(names)] for key, values in per_env.items()}
        results[name] = {"trials": trial, "summary": summarize(trial)}
        if record:
            results[name]["poses"] = torch.stack(poses)[:, k :: len(names)].numpy()
            results[name]["params"] = env.params[k :: len(names)].cpu().numpy()
            results[name]["seeds"] = env.seeds[k :: len(names)].cpu().numpy()
    return results


def _observation(sim: MujocoRollout, obs) -> Observation:
    env = sim.env
    return Observation(
        policy=obs,
        row_maps=env.history if env.cfg.observation == "row_map" else None,
        points=env.last_points,
        ring=env.lidar.ring if env.last_points is not None else None,
        dt=env.dt,
    )
