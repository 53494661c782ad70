"""What a policy reads and what its action means: its input contract (`PolicyInputs`), the frame
history (and the last action) and action -> omega.

One implementation for the simulator (PyTorch tensors, batched over environments) and the robot
(NumPy arrays, one robot): each function works on whichever it is handed, so the env, MuJoCo,
`croprl play`, the parity check and `croprl.deploy.RowFollower` cannot drift apart. No PyTorch
import: the robot runtime has NumPy and onnxruntime only.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np

from croprl.config_spec import SettingError, check_fields, choice, flag, part, setting, whole
from croprl.rowmap import RowMapConfig

# a run's env settings that are its policy's inputs (PolicyInputs' fields but the row map, the world's)
INPUT_SETTINGS = ("history", "observation", "last_command")
OBSERVATIONS = ("row_map", "points")  # a frame: the paper's row map, or the raw scan (its no-downsampling setting)


@dataclass(frozen=True)
class PolicyInputs:
    """What a trained policy reads, fixed when it was trained: every frame drawn with its `row_map`,
    the last `history` frames, then, with `last_command`, the action it chose last step.

    Part of the policy, not of the world it drives in: the training env is built from it, and so are
    evaluation's env (whatever world judges it), the loaded policy's controller and the robot's
    policy.json. A run's config holds it as env.history, env.observation, env.last_command and its
    world's row map (`croprl.policy.run_config.inputs_of`)."""

    row_map: RowMapConfig = setting(spec=part(RowMapConfig))  # phi: the row map its frames are drawn with
    history: int = setting(3, whole(at_least=1))  # tau, frames in the observation, oldest first
    observation: str = setting("row_map", choice(*OBSERVATIONS))  # what a frame is
    # the actor also reads its last action, clip(a, -1, 1): the command in flight behind the lag
    last_command: bool = setting(False, flag())

    def __post_init__(self):
        check_fields(self)

    def frame_size(self, points_per_scan: int | None = None) -> int:
        """Numbers in one frame: the row map's cells, or (x, y, z) of each of a raw scan's
        `points_per_scan` points (the sensor's, which a raw-scan policy needs told)."""
        if self.observation == "row_map":
            return self.row_map.cells_x * self.row_map.cells_y
        if points_per_scan is None:
            raise ValueError("a raw-scan policy's input size needs the sensor's points per scan")
        return 3 * int(points_per_scan)

    def actor_size(self, points_per_scan: int | None = None) -> int:
        """Numbers in the actor's input (`actor_input`): tau frames, then the last action if it reads it."""
        return self.history * self.frame_size(points_per_scan) + int(self.last_command)

    def actor_input(self, frames, last_action=None):
        """The actor's input from the frame history (N, tau, *frame) and, for a policy that reads it,
        its last action (N,): `actor_input`, the one place either is laid out."""
        if frames.ndim < 2 or frames.shape[1] != self.history:
            raise ValueError(f"this policy reads {self.history} frames, the history holds shape {tuple(frames.shape)}")
        if not self.last_command:
            return actor_input(frames)
        if last_action is None:
            raise ValueError("this policy reads its last action: give it (0 at the start of an episode)")
        return actor_input(frames, last_action)

    def to_dict(self) -> dict:
        return {"row_map": asdict(self.row_map), "history": self.history, "observation": self.observation,
                "last_command": self.last_command}

    @classmethod
    def from_dict(cls, body, where: str = "policy inputs") -> PolicyInputs:
        """The inputs `to_dict` wrote; ValueError naming the first unknown, missing or bad entry."""
        if not isinstance(body, dict):
            raise ValueError(f"{where} must be a mapping of {', '.join(f.name for f in fields(cls))}, got {body!r}")
        names = [f.name for f in fields(cls)]
        unknown = sorted(set(body) - set(names))
        if unknown:
            raise ValueError(f"{where}.{unknown[0]}: unknown entry (known: {', '.join(names)})")
        if "row_map" not in body:
            raise ValueError(f"{where}.row_map: missing")
        values = dict(body)
        try:
            if not isinstance(values["row_map"], dict):
                raise ValueError(f"{where}.row_map must be a mapping, got {values['row_map']!r}")
            values["row_map"] = RowMapConfig(**values["row_map"])
            return cls(**values)
        except SettingError as error:
            owner = "row_map." if error.owner == RowMapConfig.__name__ else ""
            raise ValueError(f"{where}.{owner}{error.name} {error.problem}") from None
        except TypeError as error:  # an unknown row map entry
            raise ValueError(f"{where}.row_map: {error}") from None


def _namespace(array):
    """numpy, or torch for a torch tensor (without importing torch where there is none)."""
    if type(array).__module__.startswith("torch"):
        import torch

        return torch
    return np


def omega_of_action(action, omega_max: float):
    """The commanded yaw rate (rad/s) of a policy action: omega = clip(a, -1, 1) * omega_max.

    `action` is a NumPy array or scalar, or a PyTorch tensor; the result is of the same kind."""
    if isinstance(action, float | int):
        action = np.float64(action)
    return action.clip(-1.0, 1.0) * omega_max


def actor_input(frames, last_action=None):
    """The actor's input: the frame history (N, tau, *frame) flattened, oldest first, then, for a
    policy that reads it, the action it chose last step (N,), clipped to [-1, 1]: the yaw rate it
    has in flight behind the robot's lag, as a fraction of omega_max (0 at the start of an episode).

    NumPy or PyTorch, like the rest of this module; the result has the frames' dtype."""
    xp = _namespace(frames)
    flat = frames.reshape(frames.shape[0], -1)
    if last_action is None:
        return flat
    last = last_action.reshape(-1, 1).clip(-1.0, 1.0)
    if last.shape[0] != flat.shape[0]:
        raise ValueError(f"last_action holds {last.shape[0]} robots' actions, the frames {flat.shape[0]}")
    last = last.astype(flat.dtype) if xp is np else last.to(flat.dtype)
    return xp.concatenate((flat, last), axis=1) if xp is np else xp.cat((flat, last), dim=1)


class FrameHistory:
    """The last tau frames (row maps, or raw scans) of N robots, oldest first: (N, tau, *frame).

    A new episode's history is its first frame, tau times, as after a reset in training. Every
    update builds a new array, so an observation handed out earlier never changes under its reader."""

    def __init__(self, frames):
        if frames.ndim < 2:
            raise ValueError(f"a frame history is (N, tau, *frame), got shape {tuple(frames.shape)}")
        self.frames = frames

    @classmethod
    def filled(cls, frame, tau: int) -> FrameHistory:
        """A history of tau copies of `frame` (N, *frame): the start of an episode."""
        if int(tau) != tau or tau < 1:
            raise ValueError(f"tau, the frames in a history, must be a whole number >= 1, got {tau!r}")
        xp = _namespace(frame)
        return cls(xp.concatenate([frame[:, None]] * int(tau), axis=1))

    @property
    def tau(self) -> int:
        return int(self.frames.shape[1])

    @property
    def latest(self):
        return self.frames[:, -1]

    def push(self, frame, restart=None) -> None:
        """Append `frame` (N, *frame) as the newest, dropping the oldest; environments `restart`
        (indices or a mask) begin new episodes: their history becomes `frame`, tau times."""
        xp = _namespace(self.frames)
        frames = xp.concatenate((self.frames[:, 1:], frame[:, None]), axis=1)
        if restart is not None:
            frames[restart] = frame[restart][:, None]
        self.frames = frames

    def restart(self, ids, frame) -> None:
        """Environments `ids` begin new episodes with `frame` (len(ids), *frame); the rest keep theirs."""
        frames = self.frames.copy() if isinstance(self.frames, np.ndarray) else self.frames.clone()
        frames[ids] = frame[:, None]
        self.frames = frames
