"""SPEC.md's evaluation protocol in MuJoCo: the same trials, controller calls and figures as
`croprl.evaluation.evaluate_fields`, with MuJoCo's robot and contacts in place of the batched simulator.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from croprl import field as F
from croprl._threads import torch_threads
from croprl.evaluation import TrialLog, evaluation_env, observation_of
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
    # the MuJoCo threads keep the cores busy (a policy call took 6x longer with 2 PyTorch threads)
    try:
        with torch_threads(1):
            return _run(controller, sim, names, length, record, progress)
    finally:
        sim.close()


def _run(controller, sim: MujocoRollout, names: list[str], length: float, record: bool, progress) -> dict:
    env, n = sim.env, sim.num_envs
    is_controller = hasattr(controller, "reset")
    if is_controller:
        controller.reset(n, env.device)
    log = TrialLog(env.params, sim.pose, record)
    cap, step = int(sim.time_cap.max()), 0
    report_every = max(1, cap // 20)
    while not bool(sim.finished.all()):
        active = ~sim.finished
        obs = sim.observations()
        with torch.inference_mode():
            actions = controller(observation_of(env, obs) if is_controller else obs)
        sim.step(actions)
        step += 1
        log.step(sim.pose, active)
        if progress is not None and step % report_every == 0:
            progress(step / cap, int((~sim.finished).sum()))
    return log.results(env, names, length, sim.success, sim.pose, sim.path_length, sim.episode_length_buf)
