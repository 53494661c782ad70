"""croprl: end-to-end crop-row navigation from 3-D LiDAR with deep reinforcement learning.

Folders follow the layers, from the robot up (each imports only those below it):

    rowmap, policy_io, config_spec, yaml_io, ranges   NumPy only: the row map, what a policy reads
                                                       and means, and how a config value is checked
    deploy/      the robot's runtime: point clouds -> row map -> ONNX policy -> (v, omega); no torch
    world/       the world tree as data: field, robot, LiDAR, terrain, reward, episodes (NumPy-free)
    sim/         the simulator: fields, robot, LiDAR casters, physics backends, perception, the env
    controllers/ the geometric row follower and the oracle, behind one Controller interface
    policy/      a trained policy: its run config, checkpoints, and the actor as a controller
    evaluate/    SPEC.md's evaluation protocol, the Table 3 sweep, play
    learn/       presets, rsl-rl training, curriculum, export
    report/      report/REPORT.md and its figures
    sim2robot/   the robot runtime held against the simulator (parity, the deploy bench)
    cli          the `croprl` command
"""

__version__ = "0.1.0"
