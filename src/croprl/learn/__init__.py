"""Training: presets, rsl-rl's runner on CropRowEnv, its logger and curriculum, the mirror symmetry,
time to quality, and `croprl export` of a trained policy for the robot."""
