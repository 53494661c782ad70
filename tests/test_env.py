"""CropRowEnv (SPEC.md "Row map", "Reward", "Episodes"): the batched rsl-rl environment, a few robots at a time.

Most tests use the `clean` world (bare stalks, a noise-free LiDAR, lag only) on a straight field, so that
a zero action drives straight down the corridor and every number can be predicted from the pose.
"""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
import torch
from rsl_rl.env import VecEnv

from croprl.policy_io import PolicyInputs
from croprl.rowmap import RowMapConfig
from croprl.sim import field as F
from croprl.sim.env import CropRowEnv, EnvConfig
from croprl.world import RewardConfig, make_world
from croprl.world.field import FieldConfig

TAU = 3
STRAIGHT = FieldConfig(amplitude=0.0, leaves_per_plant=0)


def make_env(num_envs: int = 4, episode: dict | None = None, **overrides) -> CropRowEnv:
    """A clean world on a straight field unless `world` / `fields` say otherwise; `episode` changes
    the world's episode rules ({"time_limit": 0.3}, say)."""
    world = overrides.pop("world", None) or make_world("clean", amplitude=0.0)
    if episode:
        world = replace(world, episode=replace(world.episode, **episode))
    return CropRowEnv(num_envs=num_envs, world=world, **overrides)


def zeros(env: CropRowEnv) -> torch.Tensor:
    return torch.zeros(env.num_envs, 1)


def frames(obs) -> torch.Tensor:
    """The policy observation as its row-map history (N, tau, 30, 30), oldest first."""
    return obs["policy"].view(obs.batch_size[0], -1, 30, 30)


def fresh_scan(env: CropRowEnv) -> torch.Tensor:
    """A noise-free row map taken now, at env.pose (the clean LiDAR ignores the noise key)."""
    keys = torch.zeros(env.num_envs, dtype=torch.int64)
    _, maps = env.lidar.update(env.params, env.seeds, env.pose, keys, row_map=env.world.row_map, points=False)
    return maps


# ---------------------------------------------------------------------------------------------
# Interface and observations
# ---------------------------------------------------------------------------------------------


def test_env_is_an_rsl_rl_vecenv_with_two_observation_groups():
    """'policy' holds tau = 3 flattened 30 x 30 row maps; 'privileged' a low-dimensional true state;
    step returns (obs, rewards (N,), dones (N,), extras with time_outs)."""
    env = make_env(4)
    assert isinstance(env, VecEnv) and env.num_actions == 1 and env.max_episode_length == 200
    obs = env.get_observations()
    assert obs["policy"].shape == (4, TAU * 900) and obs["policy"].dtype == torch.float32
    assert obs["privileged"].shape[0] == 4 and obs["privileged"].isfinite().all()
    obs, reward, dones, extras = env.step(zeros(env))
    assert obs["policy"].shape == (4, TAU * 900)
    assert reward.shape == (4,) and reward.dtype == torch.float32
    assert dones.shape == (4,) and dones.dtype == torch.bool
    assert extras["time_outs"].shape == (4,)


def test_history_is_oldest_first_and_filled_with_the_first_map_after_reset():
    """After a reset all tau frames are the first map; each step appends the newest map at the end,
    which equals a fresh noise-free scan at the robot's current pose, and shifts the others left."""
    env = make_env(4, world=make_world("clean"))  # curved field: the maps change as the robots move
    h = frames(env.get_observations())
    first = fresh_scan(env)
    for k in range(TAU):
        assert torch.equal(h[:, k], first)
    seen = [first]
    actions = torch.tensor([[0.2], [-0.2], [0.0], [0.1]])
    for _ in range(4):
        obs, _, dones, _ = env.step(actions)
        assert not dones.any()
        seen.append(fresh_scan(env))
        h = frames(obs)
        assert torch.equal(h[:, -1], seen[-1])  # newest last
        assert torch.equal(h[:, -2], seen[-2])  # the previous step's newest frame
        expected = ([seen[0]] * TAU + seen)[-TAU:]  # padded with the first map, oldest first
        for k in range(TAU):
            assert torch.equal(h[:, k], expected[k])
    assert not torch.equal(seen[0], seen[-1])


def test_history_length_follows_tau():
    """history = 1 is the paper's no-history setting: just the current map."""
    env = make_env(2, inputs=PolicyInputs(RowMapConfig(), history=1))
    obs, *_ = env.step(zeros(env))
    assert obs["policy"].shape == (2, 900)
    assert torch.equal(frames(obs)[:, 0], fresh_scan(env))


def test_raw_point_observation():
    """observation='points' (no downsampling) gives tau * 7200 * 3 numbers, scaled to [-1, 1] and finite
    (misses are replaced, not NaN)."""
    env = make_env(2, inputs=PolicyInputs(RowMapConfig(), observation="points"))
    for obs in (env.get_observations(), env.step(zeros(env))[0]):
        policy = obs["policy"]
        assert policy.shape == (2, TAU * 7200 * 3)
        assert policy.isfinite().all()
        assert policy.min() >= -1.0 and policy.max() <= 1.0
    history = policy.view(2, TAU, 7200, 3)
    assert not torch.equal(history[:, -1], history[:, 0])  # the robot moved: a new scan is last


def test_returned_observations_are_not_modified_later():
    """rsl-rl keeps the observation it was handed: a later step (with automatic resets inside) or a reset
    must not change tensors returned earlier."""
    env = make_env(4, episode={"time_limit": 0.3})  # every robot times out and resets at step 3
    kept = [env.get_observations()]
    copies = [kept[0].clone()]
    for _ in range(5):
        obs, *_ = env.step(torch.full((4, 1), 0.3))
        kept.append(obs)
        copies.append(obs.clone())
    env.reset()
    env.step(zeros(env))
    for obs, copy in zip(kept, copies, strict=True):
        assert torch.equal(obs["policy"], copy["policy"])
        assert torch.equal(obs["privileged"], copy["privileged"])


# ---------------------------------------------------------------------------------------------
# Reward
# ---------------------------------------------------------------------------------------------


def test_reward_is_progress_times_smoothness():
    """R = 5 * dx * clip(1 - (omega_k - omega_(k-1))^2 / 0.5, 0, 1): zero action pays 5 * progress along x;
    a changed command pays less by the smoothness factor; a big change pays nothing."""
    # centred starts: the turns below stay clear
    env = make_env(4, episode={"train_lateral": 0.0, "train_heading_deg": 0.0})

    def step(action: float, factor: float):
        x_before = env.pose[:, 0].clone()
        _, reward, dones, _ = env.step(torch.full((4, 1), action))
        assert not dones.any()
        progress = env.pose[:, 0] - x_before
        assert (progress > 0.05).all()  # about 0.0563 m per step, less the heading's cosine
        torch.testing.assert_close(reward, (5.0 * progress * factor).float())

    step(0.0, 1.0)
    step(0.3, 1.0 - (0.3 * 1.2) ** 2 / 0.5)  # omega 0 -> 0.36 rad/s: factor 0.7408
    step(0.3, 1.0)  # unchanged command: no penalty
    step(-0.3, 0.0)  # 0.36 -> -0.36 rad/s: (0.72)^2 / 0.5 > 1, clipped to 0
    step(1.0, 0.0)  # -0.36 -> 1.2 rad/s
    step(2.0, 1.0)  # actions clip to [-1, 1]: 2.0 commands 1.2 rad/s again, no change


def test_the_action_bound_term_costs_what_an_action_passes_the_clip_by():
    """Two envs alike but for action_bound_weight: their rewards differ by w * (|a| - 1)^2 where |a| > 1,
    and not at all within the clip, where the actions command the same yaw rates."""
    weight = 0.8
    world = make_world("default")
    envs = [CropRowEnv(EnvConfig(num_envs=4, world=replace(world, reward=RewardConfig(action_bound_weight=w)),
                                 mode="eval", seed=3)) for w in (0.0, weight)]
    actions = torch.tensor([[0.4], [-1.5], [1.0], [2.0]])
    (_, plain, _, _), (_, bounded, _, _) = (env.step(actions) for env in envs)
    torch.testing.assert_close(plain - bounded, torch.tensor([0.0, 0.25, 0.0, 1.0]) * weight)
    with pytest.raises(ValueError, match="action_bound_weight"):
        RewardConfig(action_bound_weight=-1.0)


def test_progress_along_the_row_pays_for_following_the_bend():
    """On a sinusoidal row the "x" progress is the step's world-x length, the "row" progress the step
    projected on the row's tangent at its mid-point. Robots starting along the tangent (within 5 deg)
    of a row 27 deg off the x axis earn more along the row than along x; on a straight row the two agree."""
    def first_rewards(field, progress):
        world = make_world("default")
        world = replace(world, field=replace(world.field, **field), reward=RewardConfig(progress=progress))
        env = CropRowEnv(EnvConfig(num_envs=4, world=world, mode="eval", seed=5))
        before = env.pose[:, :2].clone()
        _, reward, _, _ = env.step(torch.zeros(4, 1))  # omega stays 0: r_pen = 1
        return reward.double(), env.pose[:, :2] - before, before

    curve = {"frequency": 2.6, "amplitude": 0.2}
    along_x, step, before = first_rewards(curve, "x")
    along_row, step_row, _ = first_rewards(curve, "row")
    torch.testing.assert_close(step_row, step)  # the same robots drove the same steps
    torch.testing.assert_close(along_x, 5.0 * step[:, 0], rtol=1e-6, atol=1e-6)
    slope = 0.2 * 2.6 * torch.cos(2.6 * (before[:, 0] + step[:, 0] / 2))
    tangent = torch.stack([torch.ones_like(slope), slope], dim=1) / torch.sqrt(1 + slope**2)[:, None]
    torch.testing.assert_close(along_row, 5.0 * (step * tangent).sum(1), rtol=1e-6, atol=1e-6)
    assert (along_row > along_x * 1.05).all()  # cos(27 deg): a tenth more along the row than along x
    straight_x, _, _ = first_rewards({"amplitude": 0.0}, "x")
    straight_row, _, _ = first_rewards({"amplitude": 0.0}, "row")
    torch.testing.assert_close(straight_row, straight_x)
    with pytest.raises(ValueError, match="progress"):
        RewardConfig(progress="along")


def test_collision_ends_the_episode_with_the_penalty():
    """Full left turn in a straight field: the robot hits row 0 within a few seconds; that step's reward is
    5 dx - 1 < 0, dones is True and time_outs False (a failure, not a truncation), and the log counts it."""
    env = make_env(4)
    left = torch.ones(4, 1)
    crashed = torch.zeros(4, dtype=torch.bool)
    for _ in range(40):
        _, reward, dones, extras = env.step(left)
        assert not extras["time_outs"].any()
        if dones.any():
            assert (reward[dones] < -0.5).all() and (reward[dones] >= -1.0).all()
            assert (reward[~dones] >= 0).all()
            assert extras["log"]["collisions"] == 1.0
        crashed |= dones
        if crashed.all():
            break
    assert crashed.all()


def test_automatic_reset_after_done():
    """In training mode a finished robot starts a new episode at once: a new field and start, its step
    count back to 0, its yaw-rate state cleared and its history refilled with the new first map."""
    env = make_env(4, episode={"time_limit": 0.5})
    seeds = env.seeds.clone()
    starts = env.x_start.clone()
    for _ in range(4):
        env.step(torch.full((4, 1), 0.2))
    obs, _, dones, _ = env.step(torch.full((4, 1), 0.2))
    assert dones.all()
    assert (env.episode_length_buf == 0).all()
    assert (env.seeds != seeds).all() and (env.x_start != starts).all()
    torch.testing.assert_close(env.pose[:, 0], env.x_start, rtol=0, atol=0)
    assert (env.omega_prev == 0).all() and (env.omega_lagged == 0).all()
    h = frames(obs)
    assert all(torch.equal(h[:, k], fresh_scan(env)) for k in range(TAU))


def test_time_out_is_a_truncation():
    """time_limit = 0.5 s is 5 control steps: zero actions on a straight clean field run until step 5,
    where every environment is done with extras['time_outs'] True and a positive reward."""
    env = make_env(4, episode={"time_limit": 0.5})
    assert env.max_episode_length == 5
    for k in range(1, 6):
        _, reward, dones, extras = env.step(zeros(env))
        assert (reward > 0).all()
        if k < 5:
            assert not dones.any() and not extras["time_outs"].any()
    assert dones.all() and extras["time_outs"].all()
    assert extras["log"]["collisions"] == 0.0
    assert extras["log"]["length_s"] == pytest.approx(0.5)


def test_starts_never_touch_a_stalk():
    """A start that touches a stalk is drawn again: after many resets in a narrow corridor (0.55 m rows,
    where about one draw in ten touches) no robot starts in contact."""
    env = make_env(16, world=make_world("clean", amplitude=0.0, row_spacing=0.55))
    calls = []
    touching = env._touching
    env._touching = lambda ids, poses: (calls.append(ids.numel()), touching(ids, poses))[1]
    every = torch.arange(16)
    for _ in range(8):
        env.reset()
        assert not touching(every, env.pose).any()
    assert sum(calls) > 8 * 16  # redraws did happen
    # and the check itself is not vacuous: a robot put onto a stalk is touching
    rows, index = torch.zeros(16, 1, dtype=torch.int64), torch.full((16, 1, 1), 40)
    plant = F.torch_plants(env.params, env.seeds, rows, index)
    on_stalks = torch.stack((plant["x"][:, 0, 0], plant["y"][:, 0, 0], torch.zeros(16, dtype=torch.float64)), dim=1)
    assert touching(every, on_stalks).all()


def test_training_starts_are_within_the_configured_spread():
    """Training starts: lateral offset within 0.10 m of the corridor centre, heading within 10 deg of the
    row tangent, x inside the row with room for a whole episode."""
    env = make_env(16, world=make_world("clean"))
    for _ in range(3):
        env.reset()
        x, y, yaw = env.pose.unbind(-1)
        a, f = env.params[:, F.AMPLITUDE], env.params[:, F.FREQUENCY]
        assert ((y - a * torch.sin(f * x)).abs() <= 0.10).all()
        assert ((yaw - torch.atan(a * f * torch.cos(f * x))).abs() <= math.radians(10) + 1e-12).all()
        assert (x >= 1.0).all() and (x <= 100.0 - 1.0 - 0.563 * 20.0).all()


# ---------------------------------------------------------------------------------------------
# Evaluation mode
# ---------------------------------------------------------------------------------------------


def test_eval_starts_at_the_row_start():
    """Evaluation starts at x = 0, lateral offset within 0.05 m and heading within 5 deg of the tangent."""
    for fld in (FieldConfig(amplitude=0.0, row_length=3.0), FieldConfig(row_length=3.0)):
        env = make_env(16, mode="eval", fields=(fld,))
        x, y, yaw = env.pose.unbind(-1)
        a, f = env.params[:, F.AMPLITUDE], env.params[:, F.FREQUENCY]
        assert (x.abs() <= 1e-12).all()
        assert (y.abs() <= 0.05).all()  # c(0) = 0
        assert ((yaw - torch.atan(a * f)).abs() <= math.radians(5) + 1e-12).all()
        assert y.std() > 0.01  # the offsets are drawn, not all zero


def test_eval_runs_to_success_and_finished_robots_stay_put():
    """Straight clean rows of 2 m and 3 m, zero action, no start heading: every robot reaches its row end
    (success); a finished robot stays finished, its pose frozen and its reward 0, while the others go on.
    extras carry each step's poses and raw scans (NaN for finished robots)."""
    fields = (
        FieldConfig(amplitude=0.0, row_length=2.0, leaves_per_plant=0),
        FieldConfig(amplitude=0.0, row_length=3.0, leaves_per_plant=0),
    )
    env = make_env(4, mode="eval", fields=fields, episode={"eval_heading_deg": 0.0})
    length = env.params[:, F.ROW_LENGTH]
    done_at = torch.full((4,), -1)
    frozen = {}
    for k in range(1, 60):
        _, reward, dones, extras = env.step(zeros(env))
        assert torch.equal(extras["pose"], env.pose)
        assert extras["points"].shape == (4, 7200, 3)
        for e in range(4):
            if e in frozen:  # finished before this step
                assert torch.equal(env.pose[e], frozen[e]) and reward[e] == 0 and dones[e]
                assert extras["points"][e].isnan().all()
            else:
                assert not extras["points"][e].isnan().all()
        for e in dones.nonzero().squeeze(1).tolist():
            if e not in frozen:
                done_at[e] = k
                frozen[e] = env.pose[e].clone()
        if len(frozen) == 4 and k >= done_at.max() + 2:
            break
    assert extras["success"].all() and extras["finished"].all() and not extras["collided"].any()
    assert (env.pose[:, 0] >= length).all() and (env.pose[:, 0] < length + 0.0564).all()
    assert done_at.tolist() == [36, 54, 36, 54]  # ceil(L / 0.0563 m per step)


def test_eval_collision_is_a_failure():
    """In evaluation a collision finishes the robot without success."""
    env = make_env(2, mode="eval", fields=(FieldConfig(amplitude=0.0, row_length=20.0, leaves_per_plant=0),))
    for _ in range(40):
        _, _, dones, extras = env.step(torch.ones(2, 1))
        if dones.all():
            break
    assert extras["collided"].all() and extras["finished"].all() and not extras["success"].any()
    assert not extras["time_outs"].any()


# ---------------------------------------------------------------------------------------------
# Validation
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "actions",
    [
        torch.zeros(4, 2),
        torch.zeros(5, 1),
        torch.zeros(1, 4),
        torch.tensor([[0.0], [float("nan")], [0.0], [0.0]]),
        torch.tensor([[0.0], [0.0], [float("inf")], [0.0]]),
        [[0.0]] * 4,
    ],
)
def test_bad_actions_raise_and_change_nothing(actions):
    """Actions must be a finite (N, 1) tensor; a bad one raises ValueError before anything moves."""
    env = make_env(4)
    pose, steps = env.pose.clone(), env.episode_length_buf.clone()
    with pytest.raises(ValueError, match="actions"):
        env.step(actions)
    assert torch.equal(env.pose, pose) and torch.equal(env.episode_length_buf, steps)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"inputs": {"history": 3}}, "inputs"),  # its history and observation: PolicyInputs' own checks
        ({"mode": "test"}, "mode"),
        ({"num_envs": 0}, "num_envs"),
        ({"raw_scale": 0.0}, "raw_scale"),
        ({"world": "default"}, "world"),
        ({"fields": ()}, "fields"),
    ],
)
def test_invalid_env_config_raises_naming_the_field(kwargs, name):
    """An impossible environment config is refused before any simulation, naming the field."""
    with pytest.raises(ValueError, match=name):
        EnvConfig(**kwargs)


def test_a_step_holds_pytorch_to_one_thread_and_gives_the_callers_setting_back():
    from croprl.sim.threads import torch_threads

    env = CropRowEnv(num_envs=2, seed=0)
    with torch_threads(2):
        env.step(torch.zeros(2, 1))
        assert torch.get_num_threads() == 2
