"""A Gymnasium `VectorEnv` over CropRowEnv, for CleanRL, skrl or any Gymnasium vector-env user.

NumPy in and out; autoreset mode NEXT_STEP (Gymnasium's default): the step on which an episode ends
returns its final observation, and the next step resets that environment (its action is ignored)
and returns the new episode's first observation with reward 0. (Stable-Baselines3 resets on the same
step instead: `croprl.sim.sb3`.)

The contract it keeps: `reset(seed=s)` replays the same observations and rewards within one
instance; nothing returned shares memory with the simulator or with an earlier return; episode
statistics sit under `croprl_episode`, so Gymnasium's `RecordEpisodeStatistics` can write `episode`;
`reset(options={"reset_mask": m})` resets only the environments in m; a closed env raises.

Importing this module registers it as "croprl/CropRow-v0" for Gymnasium's vector API:

    envs = gym.make_vec("croprl/CropRow-v0", num_envs=64, world="robust", preset="cpu")
    envs = gym.make_vec("croprl.sim.gym_env:croprl/CropRow-v0", num_envs=64)  # imports this module first

(`make_vector_env`: a world by name, file or WorldConfig; a preset's env settings; any EnvConfig
value.) With `render_mode="rgb_array"`, `render()` returns one RGB top view per environment as
`croprl play` draws it (`croprl.sim.top_view`), so Gymnasium's `RecordVideo` records it.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from croprl.config_spec import SEED, check_value
from croprl.policy_io import INPUT_SETTINGS, PolicyInputs
from croprl.sim.env import CropRowEnv, EnvConfig
from croprl.world import WorldConfig, load_world

EPISODE_KEY = "croprl_episode"  # not "episode": that one is RecordEpisodeStatistics'
ENV_ID = "croprl/CropRow-v0"
RENDER_MODES = ("rgb_array",)


def training_env(num_envs: int, **env_kwargs) -> CropRowEnv:
    """A training-mode CropRowEnv whose finished environments wait (frozen) until the adapter resets
    them: only then is an episode's last observation scanned before its successor's first."""
    cfg = EnvConfig(num_envs=num_envs, autoreset=False, **env_kwargs)
    if cfg.mode != "train":
        raise ValueError("the NumPy adapters wrap training-mode environments (mode='train')")
    return CropRowEnv(cfg)


def single_spaces(env: CropRowEnv) -> tuple[gym.spaces.Box, gym.spaces.Box]:
    """(observation, action) space of one environment of `env`."""
    size = env.get_observations()["policy"].shape[1]
    low = np.full(size, 0.0 if env.inputs.observation == "row_map" else -1.0, dtype=np.float32)
    if env.inputs.last_command:
        low[-1] = -1.0  # the last action, clipped to [-1, 1]
    return gym.spaces.Box(low, 1.0, (size,), np.float32), gym.spaces.Box(-1.0, 1.0, (1,), np.float32)


def to_numpy(tensor: torch.Tensor) -> np.ndarray:
    """A NumPy copy: on the CPU `.numpy()` alone shares the env's buffer, so a write by the user would
    reach the frame history and the next observation."""
    return tensor.detach().cpu().numpy().copy()


def transition(env: CropRowEnv, actions) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One step of `env`: (observations, rewards float64, terminated, truncated), NumPy copies."""
    actions = np.asarray(actions, dtype=np.float32).reshape(env.num_envs, 1)
    obs, reward, dones, extras = env.step(torch.from_numpy(actions))
    truncated = to_numpy(extras["time_outs"])
    terminated = to_numpy(dones) & ~truncated
    return to_numpy(obs["policy"]), to_numpy(reward).astype(np.float64), terminated, truncated


def reset_mask_of(options: dict | None, num_envs: int) -> np.ndarray | None:
    """The validated `reset_mask` of reset's options (None: reset all), as Gymnasium's vector envs check it."""
    options = options or {}
    unknown = set(options) - {"reset_mask"}
    if unknown:
        raise ValueError(f"unknown reset options {sorted(unknown)}; the one option is 'reset_mask'")
    mask = options.get("reset_mask")
    if mask is None:
        return None
    if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_:
        raise TypeError(f"options['reset_mask'] must be a NumPy bool array, got {type(mask).__name__}")
    if mask.shape != (num_envs,):
        raise ValueError(f"options['reset_mask'] must have shape ({num_envs},), got {mask.shape}")
    if not mask.any():
        raise ValueError("options['reset_mask'] must select at least one environment")
    return mask.copy()


class CropRowVectorEnv(gym.vector.VectorEnv):
    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": list(RENDER_MODES), "render_fps": 10}

    def __init__(self, num_envs: int = 8, render_mode: str | None = None, **env_kwargs):
        if render_mode not in (None, *RENDER_MODES):
            raise ValueError(f"render_mode must be None or one of {', '.join(RENDER_MODES)}, got {render_mode!r}")
        if render_mode is not None:
            env_kwargs.setdefault("expose_points", True)  # the top view draws each scan's hits
        self.env = training_env(num_envs, **env_kwargs)
        if render_mode is not None and self.env.last_points is None:
            raise ValueError("render_mode='rgb_array' draws the LiDAR's hits: leave expose_points on")
        self.render_mode = render_mode
        # one frame a control step plays in real time (10 Hz for every built-in robot)
        self.metadata = {**type(self).metadata, "render_fps": round(1.0 / self.env.dt)}
        self._top_view = None
        self.num_envs = num_envs
        self.single_observation_space, self.single_action_space = single_spaces(self.env)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._needs_reset = np.zeros(num_envs, dtype=bool)
        self._episode_return = np.zeros(num_envs)
        self._episode_length = np.zeros(num_envs, dtype=np.int64)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Reset every environment, or those of `options["reset_mask"]` (the others keep their state and
        observation). `seed` reseeds the whole batch's streams: CropRowEnv draws every environment from one."""
        self._check_open()
        if seed is not None:
            check_value("reset: seed", seed, SEED)
        mask = reset_mask_of(options, self.num_envs)  # read, not popped: a wrapper above reads it too
        super().reset(seed=seed)
        if seed is not None:
            self.env.reseed(seed)
        if mask is None:
            obs = self.env.reset()
            mask = np.ones(self.num_envs, dtype=bool)
        else:
            obs = self.env.reset_envs(torch.from_numpy(np.flatnonzero(mask)))
        self._needs_reset[mask] = False
        self._episode_return[mask] = 0.0
        self._episode_length[mask] = 0
        return to_numpy(obs["policy"]), {}

    def step(self, actions):
        self._check_open()
        restart = self._needs_reset.copy()
        # finished environments are frozen in the env: this step moves only the live ones
        obs, reward, terminated, truncated = transition(self.env, actions)
        if restart.any():
            obs = to_numpy(self.env.reset_envs(torch.from_numpy(np.flatnonzero(restart)))["policy"])
            reward[restart] = 0.0
            terminated[restart] = False
            truncated[restart] = False
            self._episode_return[restart] = 0.0
            self._episode_length[restart] = 0
        live = ~restart
        self._episode_return[live] += reward[live]
        self._episode_length[live] += 1
        done = (terminated | truncated) & live
        infos = {}
        if done.any():
            infos[EPISODE_KEY] = {
                "r": np.where(done, self._episode_return, 0.0),
                "l": np.where(done, self._episode_length, 0),
            }
            infos[f"_{EPISODE_KEY}"] = done.copy()
        self._needs_reset = done
        return obs, reward, terminated & live, truncated & live, infos

    def render(self) -> TopViews | None:
        """One (H, W, 3) uint8 top view per environment, of the state now (Gymnasium's vector envs
        render a frame each); `render()[0]` is env 0's. Each is drawn when first read, so
        RecordVideo(record_first_only=True) draws one a step whatever num_envs is."""
        self._check_open()
        if self.render_mode is None:
            gym.logger.warn(f'render() without a render_mode: make the env with render_mode="{RENDER_MODES[0]}"')
            return None
        if self._top_view is None:
            from croprl.sim.top_view import TopViewFrames

            robot = self.env.world.robot.nominal()
            self._top_view = TopViewFrames(robot.length, robot.width, self.env.world.lidar)
        return TopViews(self._top_view, self.env)

    def _check_open(self):
        if self.closed:
            raise gym.error.ClosedEnvironmentError("CropRowVectorEnv is closed")

    def close_extras(self, **kwargs):
        self.env.close()


class TopViews(Sequence):
    """`render()`'s frames: the state of every environment at the call (copied: the env moves on),
    each environment's top view drawn when first read."""

    def __init__(self, frames, env: CropRowEnv):
        self._frames = frames
        self._state = tuple(t.detach().cpu().clone() for t in (env.pose, env.params, env.seeds, env.last_points))
        self._drawn: dict[int, np.ndarray] = {}

    def __len__(self) -> int:
        return len(self._state[0])

    def __getitem__(self, e):
        if isinstance(e, slice):
            return [self[i] for i in range(*e.indices(len(self)))]
        if not -len(self) <= e < len(self):
            raise IndexError(f"environment {e} of {len(self)}")
        e %= len(self)
        if e not in self._drawn:
            pose, params, seeds, points = self._state
            self._drawn[e] = self._frames.frame(pose[e], params[e : e + 1], seeds[e : e + 1], points[e], f"env {e}")
        return self._drawn[e]


def make_vector_env(
    num_envs: int = 1,
    world: str | Path | WorldConfig | None = None,
    render_mode: str | None = None,
    **settings,
) -> CropRowVectorEnv:
    """`num_envs` environments of `world` (a built-in name, a world file or a WorldConfig; default
    `default`) reading `PolicyInputs`' defaults (3 row maps of the world's row map), or the `history`,
    `observation` and `last_command` given; `settings` may set any other EnvConfig value (fields, seed,
    device, ...). `gym.make_vec("croprl/CropRow-v0", ...)` reaches it through `croprl.learn.gym_entry`,
    which adds a preset's settings."""
    inputs = {key: settings.pop(key) for key in INPUT_SETTINGS if key in settings}
    world = world if isinstance(world, WorldConfig) else load_world(world or "default")
    if inputs and "inputs" in settings:
        raise ValueError(f"give inputs or {', '.join(inputs)}, not both")
    if "inputs" not in settings:
        settings["inputs"] = PolicyInputs(world.row_map, **inputs)
    return CropRowVectorEnv(num_envs=num_envs, render_mode=render_mode, world=world, **settings)


if ENV_ID not in gym.registry:  # a reload registers nothing twice
    # named, not imported: a preset is training's (croprl.learn), a layer above the env
    gym.register(ENV_ID, vector_entry_point="croprl.learn.gym_entry:make_vec")
