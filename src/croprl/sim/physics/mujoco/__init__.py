"""MuJoCo as a physics backend: a second opinion on a controller, with MuJoCo's physics and contacts.

The same fields (seed for seed), starts, sensing and evaluation protocol as the kinematic backend,
with a TerraSentia-class skid-steer multibody (`model`), its embedded yaw-rate servo (`servo`) and
collisions from MuJoCo's contacts (`vehicle`, `pool`); `backend` is the `Physics` the env steps.
Needs the optional extra: `pip install 'croprl[mujoco]'`. See docs/sim2sim.md.

    from croprl.evaluate.protocol import evaluate_fields
    results = evaluate_fields(controller, world, {"straight": field}, physics="mujoco",
                              physics_options={"threads": 2})
"""
