"""MuJoCo sim-to-sim: a second opinion on a controller, with MuJoCo's physics and contacts.

The same fields (seed for seed), starts, sensing and evaluation protocol as croprl's batched
simulator, with a TerraSentia-class skid-steer multibody (`model`), its embedded yaw-rate servo
(`servo`) and collisions from MuJoCo's contacts (`vehicle`, `pool`). Needs the optional extra:
`pip install 'croprl[mujoco]'`. See docs/sim2sim.md.

    from croprl.sim2sim import evaluate_fields
    results = evaluate_fields(controller, world, {"straight": field}, trials=15, length=100.0)
"""

from __future__ import annotations

from croprl.sim2sim.evaluation import evaluate_fields  # imports without MuJoCo; needs it when called

__all__ = ["evaluate_fields"]
