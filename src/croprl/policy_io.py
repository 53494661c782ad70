"""What a policy reads and what its action means: the frame history (and the last action) and
action -> omega.

One implementation for the simulator (PyTorch tensors, batched over environments) and the robot
(NumPy arrays, one robot): each function works on whichever it is handed, so the env, MuJoCo,
`croprl play`, the parity check and `croprl.deploy.RowFollower` cannot drift apart. No PyTorch
import: the robot runtime has NumPy and onnxruntime only.
"""

from __future__ import annotations

import numpy as np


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
