"""croprl: end-to-end crop-row navigation from 3-D LiDAR with deep reinforcement learning.

One module per concept: `field` (the plantation), `robot` (skid-steer dynamics and collision),
`lidar` (the VLP-16 caster), `rowmap` (the paper's downsampling phi), `world` (presets tying them
together), `env` (the batched rsl-rl environment).
"""

__version__ = "0.1.0"
