"""Left-right mirror symmetry of the row-following task, for rsl-rl's symmetry extension.

A field mirrored about the robot's forward axis is another field of the same distribution (A sin(f x)
with A of the other sign, the same rows and plants, a sensor rolled the other way), and the right
answer to it is the mirrored yaw rate. A row map mirrors exactly: its window is centred on the
sensor's x axis (y in [-1.5, 1.5) m, SPEC.md), so cell column j is column cells_y - 1 - j mirrored.
rsl-rl's PPO appends each mini-batch's mirror image (`use_data_augmentation`) and may add a loss for
disagreeing with it (`use_mirror_loss`): Mittal et al., "Symmetry Considerations for Learning Task
Symmetric Robot Policies", ICRA 2024. A run asks for it in its config:

    algorithm:
      symmetry_cfg: {data_augmentation_func: "croprl.learn.symmetry:mirror", use_data_augmentation: true,
                     use_mirror_loss: false, mirror_loss_coeff: 0.0}
"""

from __future__ import annotations

import torch
from tensordict import TensorDict

from croprl.sim.env import PRIVILEGED_MIRROR


def mirror_row_maps(flat: torch.Tensor, cells: tuple[int, int]) -> torch.Tensor:
    """(B, tau * cells_x * cells_y) flattened row-map histories, each map mirrored left to right."""
    cells_x, cells_y = cells
    maps = flat.reshape(flat.shape[0], -1, cells_x, cells_y)
    return maps.flip(-1).reshape(flat.shape)


def mirror_actor_input(flat: torch.Tensor, cells: tuple[int, int], last_command: bool) -> torch.Tensor:
    """(B, width) actor inputs mirrored: each row map left to right, and the last action (odd in a, as
    omega = clip(a, -1, 1) omega_max is) negated for an actor that reads it after the maps."""
    if not last_command:
        return mirror_row_maps(flat, cells)
    return torch.cat((mirror_row_maps(flat[:, :-1], cells), -flat[:, -1:]), dim=1)


def mirror(env, obs: TensorDict | None = None, actions: torch.Tensor | None = None):
    """rsl-rl's data_augmentation_func: (obs with its mirror images appended, actions likewise).

    Either may be None (rsl-rl asks for one at a time), and comes back None. `env` is the CropRowEnv
    whose observations these are: its row map's shape, and whether it observes row maps at all."""
    if obs is not None:
        if env.inputs.observation != "row_map":
            # a raw scan is a list of rays in firing order: mirroring y leaves them in the wrong order
            raise ValueError(f"mirror symmetry is defined for row-map observations, not {env.inputs.observation!r}")
        row_map = env.world.row_map
        if abs(row_map.y_min + row_map.y_length / 2) > 1e-9:
            raise ValueError(f"mirror symmetry needs a row map centred on the sensor's x axis; this one spans "
                             f"y in [{row_map.y_min:g}, {row_map.y_min + row_map.y_length:g}) m")
        cells = (row_map.cells_x, row_map.cells_y)
        mirrored = {}
        for key, value in obs.items():
            if key == "policy":
                mirrored[key] = mirror_actor_input(value, cells, env.inputs.last_command)
            elif key == "privileged":
                mirrored[key] = value * torch.tensor(PRIVILEGED_MIRROR, dtype=value.dtype, device=value.device)
            else:
                raise ValueError(f"mirror: no mirror image defined for observation group {key!r}")
        obs = torch.cat([obs, TensorDict(mirrored, batch_size=obs.batch_size, device=obs.device)], dim=0)
    if actions is not None:
        # omega = clip(a, -1, 1) * omega_max is odd in a: the mirrored command is -a
        actions = torch.cat([actions, -actions], dim=0)
    return obs, actions
