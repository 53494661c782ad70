"""The simulator: the world's numbers (`croprl.world`) made into fields, robots, scans and an env.

    field        plants generated from a field's numbers and a seed; the row's centre line
    robot        the skid-steer's motion and its exact contact test
    terrain      uneven ground: the body's roll and pitch where it stands
    lidar/       the batched LiDAR: ray pattern, noise, the Numba and PyTorch casters
    physics/     backends that move the robots: `kinematic` (batched tensors) and `mujoco`
    perception   scan -> row map -> frame history, for N robots at once
    env          CropRowEnv, the task: apply action, simulate, sense, reward, reset
    gym_env, sb3 the env behind Gymnasium's and Stable-Baselines3's vector APIs
    bench, scan  `croprl bench` and `croprl scan`; embree_reference, the independent caster they check by
"""
