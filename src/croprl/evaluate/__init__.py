"""Evaluation: SPEC.md's protocol for any controller (`protocol`), the Table 3 sweep beside the
paper (`sweep`, `croprl eval`), one episode as a GIF (`play`), and the timed MuJoCo sweep (`sim2sim`)."""
