"""The optional MuJoCo dependency, imported in one place so a missing install says how to get it."""

from __future__ import annotations


def require_mujoco():
    """The `mujoco` module, or an ImportError that names the extra to install."""
    try:
        import mujoco
    except ImportError as error:
        raise ImportError(
            "croprl.sim.physics.mujoco needs MuJoCo, an optional dependency: pip install 'croprl[mujoco]'"
        ) from error
    return mujoco
