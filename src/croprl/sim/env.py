"""CropRowEnv: N robots, each in its own field, as one batched rsl-rl `VecEnv`: the task.

The env composes three parts, each usable on its own:
- **physics** (`croprl.sim.physics`): advance poses under yaw-rate commands, collisions, path length;
  a backend by name: `kinematic` (croprl's batched model) or `mujoco` (`croprl.sim.physics.mujoco`);
- **perception** (`croprl.sim.perception`): scan, the paper's row map, the frame history, given poses;
- **the task** (here): what an action means, reward, termination, resets and starts.

One control step is a short list of named phases (`_step`):

    apply action -> simulate -> count the step -> reward -> done -> bookkeeping (the episode log's
    sums, the command in flight) -> episode log -> end episodes (freeze or reset) -> sense
    (scan -> row map -> history) -> observe

Finished environments are reset before the scan, so one batched scan serves every environment (a
new episode's history is its first map, tau times), as in Isaac Lab.

On uneven ground (the world's `terrain`) the sense phase casts from each body's roll and pitch where
it stands (`attitude`), in either physics backend.

The data flow the paper describes, scan -> row map -> history -> policy -> omega, is `step` plus
the policy. Observation groups (a TensorDict): "policy", the actor's input (the last tau row maps,
oldest first, flattened; or the raw scans in the no-downsampling setting; then, for an actor that
reads it, the last action: what `EnvConfig.inputs` says, in training and evaluation alike); "privileged", a
low-dimensional true state for an asymmetric critic (lateral offset, heading error, the corridor
ahead, yaw rates).

Training mode (SPEC.md "Episodes", the world's `episode`): random start along the row, time-out after
its time_limit (a truncation, reported in extras["time_outs"]), automatic reset with a new field.
Evaluation mode: every environment starts at x = 0 of its own field and row length and runs once,
until a collision, the end of its row (success) or the time cap; finished environments stay
finished, and extras carry each robot's pose and, if asked for, the raw scan.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from croprl.policy_io import PolicyInputs, omega_of_action
from croprl.sim import field as F
from croprl.sim import robot as R
from croprl.sim.perception import Perception
from croprl.sim.physics import BACKENDS, make_physics
from croprl.sim.terrain import attitude as terrain_attitude
from croprl.sim.threads import torch_threads
from croprl.world import WorldConfig, make_world
from croprl.world.field import FieldConfig
from croprl.world.lidar import NUM_SENSOR_PARAMS, sample_sensors
from croprl.world.robot import OMEGA_MAX, SPEED

MODES = ("train", "eval")
# how each privileged number (`_privileged`) changes when the world is mirrored left to right: offsets,
# heading error and yaw rates change sign, the half row spacing does not (croprl.learn.symmetry)
PRIVILEGED_MIRROR = (-1.0,) * 9 + (1.0,)
ROBOT_STREAM = 0x726F626F74  # seeds the per-environment robot draws apart from the fields'


@dataclass
class EnvConfig:
    num_envs: int = 256
    world: WorldConfig = field(default_factory=make_world)
    fields: tuple[FieldConfig, ...] | None = None  # env e uses fields[e % len]; None: (world.field,)
    # what the actor reads (tau frames, row maps or raw scans, its last action) and the row map it reads,
    # drawn whatever `world`'s is: a policy's preprocessing is its own. None: tau = 3 maps of world.row_map
    inputs: PolicyInputs | None = None
    raw_scale: float = 10.0  # m, raw points are divided by this and clipped to [-1, 1]; misses sit at this range
    mode: str = "train"  # "train" or "eval" (the world's `episode` says how each starts and ends)
    expose_points: bool | None = None  # put raw scans in extras each step (default: on in eval mode)
    autoreset: bool = True  # training mode: reset finished environments inside step (else they wait, frozen)
    seed: int = 0
    device: str = "cpu"
    lidar_backend: str = "auto"  # "numba" (CPU kernel), "torch" (batched; the CUDA path), "auto": by device
    physics: str = "kinematic"  # the physics backend: "kinematic" (batched) or "mujoco" (croprl[mujoco])
    physics_options: dict | None = None  # passed to the backend (MuJoCo: model, servo, threads)

    def __post_init__(self):
        if int(self.num_envs) != self.num_envs or self.num_envs < 1:
            raise ValueError(f"EnvConfig.num_envs must be a whole number >= 1, got {self.num_envs!r}")
        if self.inputs is not None and not isinstance(self.inputs, PolicyInputs):
            raise ValueError(f"EnvConfig.inputs must be a policy_io.PolicyInputs or None, got {self.inputs!r}")
        if self.mode not in MODES:
            raise ValueError(f"EnvConfig.mode must be one of {MODES}, got {self.mode!r}")
        if not (isinstance(self.raw_scale, int | float) and math.isfinite(self.raw_scale) and self.raw_scale > 0):
            raise ValueError(f"EnvConfig.raw_scale must be a finite number > 0, got {self.raw_scale!r}")
        if not isinstance(self.world, WorldConfig):
            raise ValueError(f"EnvConfig.world must be a WorldConfig, got {type(self.world).__name__}")
        if self.lidar_backend not in ("auto", "numba", "torch"):
            raise ValueError(f"EnvConfig.lidar_backend must be auto, numba or torch, got {self.lidar_backend!r}")
        if self.physics not in BACKENDS:
            raise ValueError(f"EnvConfig.physics must be one of {BACKENDS}, got {self.physics!r}")
        if self.fields is not None and len(self.fields) == 0:
            raise ValueError("EnvConfig.fields must hold at least one FieldConfig (or be None)")
        if self.expose_points is None:
            self.expose_points = self.mode == "eval"

    @property
    def field_configs(self) -> tuple[FieldConfig, ...]:
        return tuple(self.fields) if self.fields is not None else (self.world.field,)


class CropRowEnv(VecEnv):
    num_actions = 1

    def __init__(self, cfg: EnvConfig | None = None, **overrides):
        cfg = replace(cfg, **overrides) if cfg is not None else EnvConfig(**overrides)
        self.cfg = cfg
        self.inputs: PolicyInputs = cfg.inputs or PolicyInputs(cfg.world.row_map)
        same_map = self.inputs.row_map == cfg.world.row_map
        self.world: WorldConfig = cfg.world if same_map else replace(cfg.world, row_map=self.inputs.row_map)
        self.robot_cfg = cfg.world.robot
        self.num_envs = cfg.num_envs
        self.device = torch.device(cfg.device)
        self.dt = self.robot_cfg.control_dt
        self.fields = cfg.field_configs
        n, dev = self.num_envs, self.device
        self.physics = make_physics(cfg.physics, n, self.world, self.fields, dev, **(cfg.physics_options or {}))
        self.perception = Perception(
            self.world, n, self.inputs.observation, self.inputs.history, cfg.raw_scale, cfg.expose_points, cfg.seed,
            dev, cfg.lidar_backend,
        )
        self.lidar = self.perception.lidar
        self._generator = torch.Generator().manual_seed(cfg.seed)
        # the robot's numbers come from a stream of their own: a range added to the world changes
        # which robots are drawn, not which fields and starts
        self._robot_generator = torch.Generator().manual_seed(cfg.seed ^ ROBOT_STREAM)
        self.robots = R.robot_params(self.robot_cfg, n).to(dev)  # (N, NUM_ROBOT_PARAMS), per episode
        self._env_ids = torch.arange(n, device=dev)
        leaves = max(int(f.max_value("leaves_per_plant")) for f in self.fields)
        self._collide_leaves = leaves if self.world.leaves_collide else 0
        self.max_episode_length = round(cfg.world.episode.time_limit / self.dt)
        self.episode_length_buf = torch.zeros(n, dtype=torch.long, device=dev)
        self.omega_prev = torch.zeros(n, dtype=torch.float64, device=dev)
        self.params = torch.zeros(n, F.NUM_PARAMS, dtype=torch.float64, device=dev)
        self.seeds = torch.zeros(n, dtype=torch.int64, device=dev)
        self.x_start = torch.zeros(n, dtype=torch.float64, device=dev)
        self._abs_omega_sum = torch.zeros(n, dtype=torch.float64, device=dev)
        self._smooth_sum = torch.zeros(n, dtype=torch.float64, device=dev)
        self.finished = torch.zeros(n, dtype=torch.bool, device=dev)
        self.success = torch.zeros(n, dtype=torch.bool, device=dev)
        self.collided = torch.zeros(n, dtype=torch.bool, device=dev)
        self.time_cap = torch.full((n,), self.max_episode_length, dtype=torch.long, device=dev)
        # evaluation, and training without autoreset, keep finished environments frozen
        self._freezes = cfg.mode == "eval" or not cfg.autoreset
        self.extras: dict = {}
        with torch.inference_mode():
            self._reset(self._env_ids, new_field=True)
            self.perception.begin(self.params, self.seeds, self.pose, self.attitude())

    # What the parts hold, read through the env (a robot's state lives in its physics backend).

    @property
    def pose(self) -> torch.Tensor:
        """(N, 3) float64 robot poses (x, y, yaw) in the world frame."""
        return self.physics.pose

    @property
    def omega_lagged(self) -> torch.Tensor:
        """(N,) rad/s, the yaw rate the robot's low-level loop tracks (the MuJoCo robot's gyro)."""
        return self.physics.yaw_rate

    @property
    def last_action(self) -> torch.Tensor | None:
        """(N,) the last commanded yaw rate as a fraction of omega_max, if the actor reads it; else None."""
        return self.omega_prev / self.robots[:, OMEGA_MAX] if self.inputs.last_command else None

    @property
    def path_length(self) -> torch.Tensor:
        return self.physics.path_length

    def attitude(self) -> torch.Tensor | None:
        """(N, 2) float64 each body's (roll, pitch), rad, on the world's ground where it stands now
        (croprl.sim.terrain); None on level ground. The LiDAR is cast from it, in either physics."""
        if self.world.terrain.flat:
            return None
        return terrain_attitude(self.world.terrain, self.seeds, self.pose)

    @property
    def sensors(self) -> torch.Tensor:
        """(N, NUM_SENSOR_PARAMS) each robot's mount height, range noise, dropout and mount roll and
        pitch (deg) this episode."""
        return self.perception.sensors

    @property
    def history(self) -> torch.Tensor:
        """(N, tau, *frame) the last tau frames, oldest first."""
        return self.perception.history.frames

    @property
    def last_points(self) -> torch.Tensor | None:
        """(N, P, 3) the newest raw scans (when the env keeps them), NaN = no return."""
        return self.perception.last_points

    @property
    def step_dt(self) -> float:
        """s, one control step: rsl-rl's RND scales its intrinsic reward by `env.unwrapped.step_dt`."""
        return self.dt

    @property
    def unwrapped(self) -> CropRowEnv:
        return self  # no wrapper: Isaac Lab's convention, which rsl-rl reads

    def close(self) -> None:
        """Release what the physics backend holds (MuJoCo's worker threads)."""
        close = getattr(self.physics, "close", None)
        if close is not None:
            close()

    def set_distribution(self, world: WorldConfig) -> None:
        """Draw new episodes from `world`'s field, robot, sensor and terrain ranges (a curriculum's
        step: croprl.learn.curriculum). It must lie within the world the env was built for, whose largest
        values size the caster's culling and the collision test's reach."""
        built = self.cfg.world
        for part, names in (("field", ("leaves_per_plant", "leaf_reach_max", "jitter", "radius_max")),
                            ("robot", ("speed",)), ("lidar", ("range_noise_std",))):
            for name in names:
                new, old = getattr(world, part).max_value(name), getattr(built, part).max_value(name)
                if new > old:
                    raise ValueError(f"set_distribution: {part}.{name} up to {new} exceeds the env's {old}")
        self.world = replace(self.world, field=world.field, robot=world.robot, lidar=world.lidar,
                             terrain=world.terrain)
        self.robot_cfg = self.world.robot
        self.fields = (world.field,)

    def reseed(self, seed: int) -> None:
        """Draw fields and starts, and the sensor noise, from `seed` again (takes effect at the next reset)."""
        self._generator.manual_seed(seed)
        self._robot_generator.manual_seed(seed ^ ROBOT_STREAM)
        self.perception.reseed(seed)

    # ------------------------------------------------------------------------------------------
    # VecEnv
    # ------------------------------------------------------------------------------------------

    # The env's state is updated in place under inference mode, whoever calls: rsl-rl steps it inside
    # torch.inference_mode(), and a tensor made there cannot be updated in place outside it.

    @torch.inference_mode()
    def get_observations(self) -> TensorDict:
        return self._observations()

    @torch.inference_mode()
    def reset(self) -> TensorDict:
        """Reset every environment (a new field and start each)."""
        self._reset(self._env_ids, new_field=True)
        self.perception.begin(self.params, self.seeds, self.pose, self.attitude())
        return self._observations()

    @torch.inference_mode()
    def reset_envs(self, ids: torch.Tensor) -> TensorDict:
        """Start new episodes (new fields) in environments `ids` only; returns every observation."""
        ids = torch.as_tensor(ids, dtype=torch.long, device=self.device).reshape(-1)
        if ids.numel():
            self._reset(ids, new_field=True)
            self.perception.restart(ids, self.params, self.seeds, self.pose, self.attitude())
        return self._observations()

    def step(self, actions: torch.Tensor):
        # the step's PyTorch work is many small ops between kernels that already use every core: a
        # second PyTorch thread made it up to 1.6x slower on a loaded 2-core machine
        with torch_threads(1):
            return self._step(actions)

    @torch.inference_mode()
    def _step(self, actions: torch.Tensor):
        actions, omega_cmd = self._apply_action(actions)
        active = self._running()
        position_before = self.pose[:, :2].clone()
        collided = self._simulate(omega_cmd, active)
        self._count_step(active)
        smoothness = self._smoothness(omega_cmd)
        reward = self._reward(position_before, actions, smoothness, collided, active)
        terminated, truncated = self._done(collided)
        dones = terminated | truncated
        self._bookkeep(omega_cmd, smoothness, active)
        self.extras = {"time_outs": truncated.clone(), "log": self._episode_log(dones, terminated)}
        new_episodes = self._end_episodes(dones)
        self.extras.update(self._eval_extras())
        self._sense(active, new_episodes)
        self.extras.update(self._scan_extras())
        return self._observations(), reward.float(), dones, self.extras

    # ------------------------------------------------------------------------------------------
    # Phases
    # ------------------------------------------------------------------------------------------

    def _apply_action(self, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Actions (N, 1) -> (the validated actions (N,) float64, the commanded yaw rates (N,) in rad/s)."""
        if not isinstance(actions, torch.Tensor):
            raise ValueError(f"actions must be a torch.Tensor of shape ({self.num_envs}, 1), got {type(actions)}")
        if actions.shape not in ((self.num_envs, 1), (self.num_envs,)):
            raise ValueError(f"actions must have shape ({self.num_envs}, 1), got {tuple(actions.shape)}")
        actions = actions.reshape(self.num_envs).to(self.device, torch.float64)
        if not torch.isfinite(actions).all():
            bad = (~torch.isfinite(actions)).nonzero().squeeze(1)[:5].tolist()
            raise ValueError(f"actions must be finite; environments {bad} got NaN or inf")
        return actions, self.commanded_omega(actions)

    def commanded_omega(self, actions: torch.Tensor) -> torch.Tensor:
        """(N,) rad/s, the yaw rates that actions (N, 1) in [-1, 1] command: each robot's own omega_max."""
        actions = actions.reshape(self.num_envs).to(self.device, torch.float64)
        return omega_of_action(actions, self.robots[:, OMEGA_MAX])

    def _running(self) -> torch.Tensor | None:
        """(N,) bool, the environments that take this step (finished frozen ones sit out); None: all."""
        return ~self.finished if self._freezes else None

    def _simulate(self, omega_cmd: torch.Tensor, active: torch.Tensor | None) -> torch.Tensor:
        """The physics backend drives every running robot one control period."""
        collided = self.physics.step(self.params, self.seeds, omega_cmd, active)
        self.collided |= collided
        return collided

    def _count_step(self, active: torch.Tensor | None) -> None:
        """Each running episode is one step longer: `_done`'s time-out and the episode log read it."""
        self.episode_length_buf += self._live(active).long()

    def _smoothness(self, omega_cmd: torch.Tensor) -> torch.Tensor:
        """(N,) in [0, 1], SPEC.md's smoothness term: 1 for the last command again, 0 a sigma away."""
        sigma = self.world.reward.smoothness_sigma
        return (1.0 - (omega_cmd - self.omega_prev) ** 2 / sigma).clamp(0.0, 1.0)

    def _reward(self, position_before, actions, smoothness, collided, active) -> torch.Tensor:
        """(N,) progress times smoothness, less the collision, centring and action-bound penalties."""
        cfg = self.world.reward
        r_task = cfg.task_weight * self._progress(position_before)
        reward = r_task * smoothness - cfg.collision_penalty * collided.double()
        if cfg.centre_weight > 0:
            offset = self._lateral_offset() / (self.params[:, F.ROW_SPACING] / 2)
            reward = reward - cfg.centre_weight * offset**2
        if cfg.action_bound_weight > 0:
            reward = reward - cfg.action_bound_weight * (actions.abs() - 1.0).clamp_min(0.0) ** 2
        if active is not None:
            reward = torch.where(active, reward, torch.zeros_like(reward))
        return reward

    def _progress(self, position_before: torch.Tensor) -> torch.Tensor:
        """(N,) m, each robot's progress this step: along world x, or along its row's tangent at the
        step's mid-point (world.reward.progress)."""
        step = self.pose[:, :2] - position_before
        if self.world.reward.progress == "x":
            return step[:, 0]
        slope = F.centre_slope(self.params, position_before[:, 0] + step[:, 0] / 2)
        return (step[:, 0] + slope * step[:, 1]) / torch.sqrt(1.0 + slope**2)

    def _lateral_offset(self) -> torch.Tensor:
        """(N,) m, each robot's y from its field's centre line, at its x."""
        return F.lateral_offset(self.params, self.pose[:, 0], self.pose[:, 1])

    def _done(self, collided: torch.Tensor):
        """(terminated, truncated) (N,) bool: a collision, the row's end, or the time cap."""
        reached_end = self.pose[:, 0] >= self.params[:, F.ROW_LENGTH]
        timed_out = self.episode_length_buf >= self.time_cap
        if self.cfg.mode == "eval":
            self.success |= reached_end & ~collided & ~self.finished
            terminated = collided | reached_end
        else:
            terminated = collided
            timed_out = timed_out | reached_end  # the row ran out: not a failure
        return terminated, timed_out & ~terminated

    def _bookkeep(self, omega_cmd: torch.Tensor, smoothness: torch.Tensor, active: torch.Tensor | None) -> None:
        """The episode log's running sums, and the command in flight that the next step's smoothness reads."""
        live = self._live(active)
        self._abs_omega_sum += torch.where(live, omega_cmd.abs(), 0.0)
        self._smooth_sum += torch.where(live, smoothness, 0.0)
        self.omega_prev = torch.where(active, omega_cmd, self.omega_prev) if active is not None else omega_cmd

    def _live(self, active: torch.Tensor | None) -> torch.Tensor:
        """(N,) bool, `active`, or every environment where it is None."""
        return torch.ones(self.num_envs, dtype=torch.bool, device=self.device) if active is None else active

    def _end_episodes(self, dones: torch.Tensor) -> torch.Tensor | None:
        """Frozen environments that are done stay finished; the others start new episodes (new fields)
        now, before the scan, so it is already their first. Returns the restarted ids, or None."""
        if self._freezes:
            self.finished |= dones
            return None
        if not dones.any():
            return None
        new_episodes = dones.nonzero().squeeze(1)
        self._reset(new_episodes, new_field=True)
        return new_episodes

    def _eval_extras(self) -> dict:
        """Evaluation mode's extras: each robot's pose and how its trial stands (else nothing)."""
        if self.cfg.mode != "eval":
            return {}
        return {
            "pose": self.pose.clone(),
            "finished": self.finished.clone(),
            "success": self.success.clone(),
            "collided": self.collided.clone(),
        }

    def _sense(self, active: torch.Tensor | None, new_episodes: torch.Tensor | None) -> None:
        """One batched scan of every environment, the first scans of new episodes included."""
        self.perception.sense(
            self.params, self.seeds, self.pose, active, restart=new_episodes, attitude=self.attitude()
        )

    def _scan_extras(self) -> dict:
        """The newest raw scans and their rings, when the env exposes them."""
        points = self.last_points
        if points is None or not self.cfg.expose_points:
            return {}
        return {"points": points, "ring": self.lidar.ring}

    def _episode_log(self, dones: torch.Tensor, terminated: torch.Tensor) -> dict:
        """Means over the episodes that ended this step, for rsl-rl's Episode/ tags (empty if none)."""
        if self._freezes:
            dones = dones & ~self.finished
        if not dones.any():
            return {}
        steps = self.episode_length_buf[dones].clamp_min(1).double()
        # plain names: rsl-rl's logger writes them as Episode/<name>, beside its other Episode/ tags
        return {
            "distance": (self.pose[dones, 0] - self.x_start[dones]).mean().item(),
            "collisions": self.collided[dones].double().mean().item(),
            "mean_abs_omega": (self._abs_omega_sum[dones] / steps).mean().item(),
            "smoothness": (self._smooth_sum[dones] / steps).mean().item(),
            "length_s": (steps * self.dt).mean().item(),
        }

    def _observations(self) -> TensorDict:
        return TensorDict(
            {"policy": self.inputs.actor_input(self.history, self.last_action), "privileged": self._privileged()},
            batch_size=[self.num_envs],
            device=self.device,
        )

    def _privileged(self) -> torch.Tensor:
        """Low-dimensional true state for a critic: where the corridor is, relative to the robot."""
        x, y, yaw = self.pose.unbind(-1)
        tangent = torch.atan(F.centre_slope(self.params, x))
        ahead = torch.tensor([0.5, 1.0, 1.5, 2.0, 3.0], dtype=torch.float64, device=self.device)
        centre_ahead = F.centre_y(self.params, x[:, None] + ahead) - y[:, None]
        features = [
            self._lateral_offset()[:, None],
            torch.sin(yaw - tangent)[:, None],
            centre_ahead,
            self.omega_lagged[:, None],
            self.omega_prev[:, None],
            (self.params[:, F.ROW_SPACING] / 2)[:, None],
        ]
        return torch.cat(features, dim=1).float()

    # ------------------------------------------------------------------------------------------
    # Resets
    # ------------------------------------------------------------------------------------------

    def _reset(self, ids: torch.Tensor, new_field: bool):
        cfg, g = self.cfg, self._generator
        if ids.numel() == 0:
            return
        if new_field:
            self.params[ids] = F.sample_params(list(self.fields), ids.cpu(), g).to(self.device)
            self.seeds[ids] = F.sample_seeds(list(self.fields), ids.cpu(), g).to(self.device)
        self.robots[ids] = R.sample_robots(self.robot_cfg, ids.numel(), self._robot_generator).to(self.device)
        draws = torch.rand(ids.numel(), NUM_SENSOR_PARAMS, generator=self._robot_generator, dtype=torch.float64)
        sensors = sample_sensors(self.world.lidar, ids.numel(), draws.numpy())
        self.perception.sensors[ids] = torch.as_tensor(sensors, device=self.device)
        speed = self.robots[ids, SPEED]
        length = self.params[ids, F.ROW_LENGTH]
        if cfg.mode == "eval":
            self.time_cap[ids] = torch.ceil(self.world.episode.eval_time_factor * length / speed / self.dt).long()
        start = self.pose.clone()
        pending = ids
        for _ in range(50):
            start[pending] = self._draw_start(pending, length if pending is ids else self.params[pending, F.ROW_LENGTH])
            touching = self._touching(pending, start[pending])
            pending = pending[touching]
            if pending.numel() == 0:
                break
        else:
            raise RuntimeError(
                f"could not find a collision-free start in 50 draws for environments {pending[:5].tolist()}: "
                "is the corridor narrower than the robot?"
            )
        self.physics.place(ids, start[ids], self.robots[ids])
        self.x_start[ids] = self.pose[ids, 0]
        for buf in (self.omega_prev, self._abs_omega_sum, self._smooth_sum):
            buf[ids] = 0.0
        self.episode_length_buf[ids] = 0
        self.finished[ids] = False
        self.success[ids] = False
        self.collided[ids] = False

    def _draw_start(self, ids: torch.Tensor, length: torch.Tensor) -> torch.Tensor:
        """Start poses (len(ids), 3) by SPEC.md "Episodes": near the corridor centre, along the row tangent."""
        episode, g, n = self.world.episode, self._generator, ids.numel()
        u = torch.rand(n, 3, generator=g, dtype=torch.float64).to(self.device)
        if self.cfg.mode == "eval":
            x = torch.zeros(n, dtype=torch.float64, device=self.device)
            lateral, heading_deg = episode.eval_lateral, episode.eval_heading_deg
        else:
            travel = self.robots[ids, SPEED] * episode.time_limit
            lo = torch.full_like(length, episode.start_margin)
            hi = (length - travel - episode.start_margin).clamp_min(lo)
            x = lo + u[:, 0] * (hi - lo)
            lateral, heading_deg = episode.train_lateral, episode.train_heading_deg
        fields = self.params[ids]
        y = F.centre_y(fields, x) + (2 * u[:, 1] - 1) * lateral
        yaw = torch.atan(F.centre_slope(fields, x)) + (2 * u[:, 2] - 1) * math.radians(heading_deg)
        return torch.stack((x, y, yaw), dim=1)

    def _touching(self, ids: torch.Tensor, poses: torch.Tensor) -> torch.Tensor:
        """(len(ids),) bool: a robot at `poses` would touch a plant of its field (a start to draw again)."""
        cfg = self.robot_cfg
        plants, leaf_geometry = R.nearby_plants(
            self.params[ids], self.seeds[ids], poses, cfg.half_diagonal + 0.05, self._collide_leaves
        )
        return R.touching(poses, plants, leaf_geometry, cfg)
