"""rsl-rl's training logger, with croprl's evaluation tags and a one-line progress print.

Every tag rsl-rl writes (Train/mean_reward, Loss/..., Policy/mean_std, Perf/..., Episode/...) is
rsl-rl's own, against its iteration axis, so a croprl run lines up with other rsl-rl runs in one
TensorBoard. After them, each iteration, `after_iteration(it, total_it)` (the runner's hook: periodic
evaluation, best checkpoint) may return more scalars, written on the same axis. croprl adds
Perf/total_env_steps, which keeps the x axis of its older logs (environment steps) one lookup away.
"""

from __future__ import annotations

import contextlib
import io
import math
import time
from collections.abc import Callable

from rsl_rl.utils.logger import Logger


class CropRowLogger(Logger):
    def __init__(self, *args, after_iteration: Callable[[int, int], dict | None], **kwargs):
        super().__init__(*args, **kwargs)
        self.after_iteration = after_iteration
        self.started = time.time()
        self.purge_step: int | None = None  # set by a resume: the iteration it goes on from

    def init_logging_writer(self) -> None:
        super().init_logging_writer()
        self.started = time.time()  # rsl-rl's learn calls this once, before its first iteration
        from torch.utils.tensorboard import SummaryWriter

        if self.purge_step is not None and type(self.writer) is SummaryWriter:
            # a run killed after its last checkpoint logged iterations that the resumed run logs again:
            # TensorBoard's purge_step hides every earlier event at or past it (rsl-rl opens its writer
            # without one, so it is reopened here)
            self.writer.close()
            self.writer = SummaryWriter(log_dir=self.log_dir, flush_secs=10, purge_step=self.purge_step)

    def log(self, it: int, start_it: int, total_it: int, collect_time: float, learn_time: float, **kwargs) -> None:
        # rsl-rl averages and then clears the episode logs: read the two the progress line shows first
        episode = {key: self._episode_mean(key) for key in ("distance", "collisions")}
        # rsl-rl's 30-line block per iteration buries the evaluation lines; one line below says the same
        with contextlib.redirect_stdout(io.StringIO()):
            super().log(it, start_it, total_it, collect_time, learn_time, **kwargs)
        extra = self.after_iteration(it, total_it) or {}
        if self.writer is None:
            return
        self.writer.add_scalar("Perf/total_env_steps", self.tot_timesteps, it)
        for tag, value in extra.items():
            self.writer.add_scalar(tag, value, it)
        self._print(it, start_it, total_it, collect_time + learn_time, episode, kwargs["action_std"], extra)

    def _episode_mean(self, key: str) -> float:
        values = [float(log[key]) for log in self.ep_extras if key in log]  # croprl's env logs one number a step
        return sum(values) / len(values) if values else math.nan

    def _print(self, it, start_it, total_it, iteration_time, episode, action_std, extra) -> None:
        collection_size = self.cfg["num_steps_per_env"] * self.num_envs * self.gpu_world_size
        mean_return = sum(self.rewbuffer) / len(self.rewbuffer) if self.rewbuffer else math.nan
        line = (
            f"it {it + 1:4d}/{total_it} | {collection_size / iteration_time:6.0f} steps/s | "
            f"return {mean_return:6.2f} | dist {episode['distance']:5.2f} m | "
            f"coll {100 * episode['collisions']:3.0f} % | std {action_std.mean().item():.2f}"
        )
        if "Eval/deterministic_distance" in extra:
            det, smp = extra["Eval/deterministic_distance"], extra["Eval/sampled_distance"]
            line += f" | eval: det {det:5.1f} smp {smp:5.1f} m"
        # wall time, evaluation included (rsl-rl's own ETA counts collection and learning only)
        eta = (time.time() - self.started) / (it + 1 - start_it) * (total_it - it - 1)
        print(line + f" | ETA {int(eta // 60)}m{int(eta % 60):02d}s", flush=True)
