"""rsl-rl's OnPolicyRunner on CropRowEnv: its learning loop, croprl's checkpoints and evaluation.

The loop (rollout, NaN check, PPO update, logging) is rsl-rl's `learn`. croprl extends it through the
runner's seams: `_configure_multi_gpu` (gloo on CPU, where rsl-rl only knows NCCL), `save`/`load`
(croprl's atomic checkpoints carrying the run config, not rsl-rl's model_{it}.pt files), and the
logger's per-iteration hook (periodic evaluation, best checkpoint, time-to-quality snapshots).
rsl-rl's own options (its logger, RND, observation normalization) reach it from the run's config
through `run_config.rsl_rl_config`, and its checkpoints carry what its own `load` reads (`iter`).

Iterations: rsl-rl numbers them from 0 and logs iteration `it` at step `it`; croprl's checkpoints
and its `iterations` config count completed iterations (it + 1), so a resumed run starts rsl-rl's
loop at the count it saved and its TensorBoard steps continue where the first part stopped.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import torch
from rsl_rl.runners import OnPolicyRunner

import croprl
from croprl.evaluate.protocol import evaluate
from croprl.learn.curriculum import blend, level_at
from croprl.learn.logger import CropRowLogger
from croprl.policy.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from croprl.policy.controller import PolicyController
from croprl.policy.run_config import make_env, rsl_rl_config, world_of
from croprl.sim.threads import UpdateThreads, torch_threads
from croprl.world import load_world


class CropRowRunner(OnPolicyRunner):
    """Trains the run `cfg` (a resolved croprl config) into `run_dir`; only rank 0 of a torchrun
    job gets a run_dir, and without one nothing is logged, evaluated or saved."""

    def __init__(self, cfg: dict, run_dir: Path | None = None):
        rank, world_size = int(os.getenv("RANK", "0")), int(os.getenv("WORLD_SIZE", "1"))
        if world_size > 1 and str(cfg["device"]).startswith("cuda"):
            cfg = {**cfg, "device": f"cuda:{int(os.getenv('LOCAL_RANK', '0'))}"}  # one GPU a process
        self.run_cfg, self.run_dir = cfg, run_dir
        self.iterations_done = 0
        self.best_score = -float("inf")
        self.launch_time = time.time()
        self.update_threads = UpdateThreads.for_run(cfg)
        torch.set_num_threads(self.update_threads.rollout)
        torch.manual_seed(cfg["seed"] * 1000 + rank)
        log_dir = str(run_dir) if run_dir is not None else None
        super().__init__(make_env(cfg, rank), rsl_rl_config(cfg), log_dir, cfg["device"])
        # rsl-rl's loop calls alg.update() once an iteration: there the update gets its own thread count
        self._ppo_update = self.alg.update
        self.alg.update = self._update_at_chosen_threads
        self.logger = CropRowLogger(
            log_dir=log_dir,
            cfg=self.cfg,
            env_cfg=self.env.cfg,
            num_envs=self.env.num_envs,
            is_distributed=self.is_distributed,
            gpu_world_size=self.gpu_world_size,
            gpu_global_rank=self.gpu_global_rank,
            device=self.device,
            after_iteration=self._after_iteration,
        )
        self.curriculum = cfg.get("curriculum")
        if self.curriculum:
            self._start_world = load_world(self.curriculum["start"])
            self._widen(0, int(cfg["iterations"]))
            self.env.reset()  # the first episodes too are the curriculum's
        # the git state of croprl's source, not of rsl-rl's (installed from a wheel: no repository)
        self.logger.git_status_repos = [croprl.__file__]
        self._last_save = time.time()
        if self.writes:
            # a kill during a write leaves its temporary file; the checkpoint it was replacing is intact
            for stale in (run_dir / "checkpoints").glob(".*.tmp"):
                stale.unlink(missing_ok=True)

    @property
    def writes(self) -> bool:
        """Whether this process logs and saves (rank 0 with a run directory)."""
        return self.run_dir is not None and self.gpu_global_rank == 0

    def learn_until(self, total: int) -> None:
        """Train until `total` iterations are done in all (rsl-rl's `learn(n)` runs n more)."""
        if total > self.iterations_done:
            self.learn(total - self.iterations_done)

    # -- rsl-rl's seams -----------------------------------------------------------------------

    def learn(self, num_learning_iterations: int, init_at_random_ep_len: bool = False) -> None:
        super().learn(num_learning_iterations, init_at_random_ep_len)
        # rsl-rl leaves its counter at the last iteration run, which a second learn() would run again
        self.current_learning_iteration = self.iterations_done

    def _configure_multi_gpu(self) -> None:
        """rsl-rl's runner initialises NCCL on CUDA; on CPU the gloo backend does the same all-reduces."""
        if str(self.device).startswith("cuda") or int(os.getenv("WORLD_SIZE", "1")) == 1:
            super()._configure_multi_gpu()
            return
        self.gpu_world_size = int(os.getenv("WORLD_SIZE"))
        self.gpu_local_rank = int(os.getenv("LOCAL_RANK", "0"))
        self.gpu_global_rank = int(os.getenv("RANK", "0"))
        self.is_distributed = True
        self.cfg["multi_gpu"] = {
            "global_rank": self.gpu_global_rank,
            "local_rank": self.gpu_local_rank,
            "world_size": self.gpu_world_size,
        }
        torch.distributed.init_process_group(backend="gloo", rank=self.gpu_global_rank, world_size=self.gpu_world_size)

    def save(self, path: str | None = None, infos: dict | None = None) -> None:
        """rsl-rl asks for model_{it}.pt every save_interval iterations and at the end; croprl keeps
        one newest checkpoint instead, written atomically with the run's config: checkpoints/latest.pt."""
        self._save_as("latest")

    def load(self, path, load_cfg: dict | None = None, strict: bool = True, map_location: str | None = None):
        payload = load_checkpoint(path, map_location=map_location or self.device)
        for key in ("actor_state_dict", "critic_state_dict", "optimizer_state_dict", "iteration"):
            if key not in payload:
                raise CheckpointError(f"{path} is not a croprl training checkpoint (no {key!r})")
        self.alg.load(payload, load_cfg, strict=strict)
        self.iterations_done = self.current_learning_iteration = int(payload["iteration"])
        if self.curriculum:  # a resumed run goes on at its level, not at the start world's
            self._widen(self.iterations_done, int(self.run_cfg["iterations"]))
        self.best_score = float(payload.get("best_score", -float("inf")))
        best = Path(path).parent / "best.pt"
        if best.is_file() and Path(path) != best:
            # best.pt may have been written after latest.pt: a worse policy must not replace it
            self.best_score = max(self.best_score, float(load_checkpoint(best).get("best_score", -float("inf"))))
        # rsl-rl's running totals (its time axis, "Total steps"): continued, not restarted
        collection = self.cfg["num_steps_per_env"] * self.env.num_envs * self.gpu_world_size
        self.logger.tot_timesteps = int(payload.get("env_steps", self.iterations_done * collection))
        self.logger.tot_time = float(payload.get("train_time_s", 0.0))
        # what the killed run logged after this checkpoint is hidden, not shown twice beside the new values
        self.logger.purge_step = self.iterations_done
        return payload.get("infos")

    def _update_at_chosen_threads(self, *args, **kwargs):
        count = self.update_threads.next()
        start = time.perf_counter()
        with torch_threads(count):
            out = self._ppo_update(*args, **kwargs)
        self.update_threads.record(count, time.perf_counter() - start)
        return out

    # -- croprl's per-iteration hook (called by the logger after rsl-rl's own logging) --------

    def _after_iteration(self, it: int, total_it: int) -> dict | None:
        self.iterations_done = done = it + 1
        if self.curriculum:
            self._widen(done, int(self.run_cfg["iterations"]))
        if not self.writes:
            return None
        scalars = None
        if done % self.run_cfg["eval"]["interval"] == 0 or done == total_it:
            scalars = self.periodic_eval(done)
            score = 0.5 * (scalars["Eval/deterministic_distance"] + scalars["Eval/sampled_distance"])
            if score > self.best_score:
                self.best_score = score
                self._save_as("best")
            self._save_as("latest")  # a resume restarts from an evaluated point, its best score known
        elif time.time() - self._last_save >= self.run_cfg.get("checkpoint_seconds", 120.0):
            self._save_as("latest")  # a kill loses at most checkpoint_seconds of training
        snapshot = self.run_cfg.get("snapshot_interval", 0)
        if snapshot and done % snapshot == 0:
            # the actor alone, stamped with the wall time since launch: for time-to-quality measurements
            save_checkpoint(
                {
                    "actor_state_dict": self.alg.get_policy().state_dict(),
                    "config": self.run_cfg,
                    "iteration": done,
                    "wall_s": time.time() - self.launch_time,
                },
                self.run_dir / "snapshots" / f"iter_{done:05d}.pt",
            )
        # the thread count this iteration's update ran at (torch_threads: auto re-chooses it)
        scalars = {**(scalars or {}), "Perf/torch_threads": self.update_threads.current}
        if self.curriculum:
            scalars["Curriculum/level"] = self.curriculum_level
        return scalars

    def _widen(self, done: int, total: int) -> None:
        """The curriculum's step: the next episodes are drawn from the world at this level."""
        self.curriculum_level = level_at(self.curriculum, done, total)
        hold = tuple(self.curriculum.get("hold", ()))
        self.env.set_distribution(blend(self._start_world, world_of(self.run_cfg), self.curriculum_level, hold))

    def periodic_eval(self, seed: int) -> dict:
        """The training field, mean and sampled actions: what selects the best checkpoint."""
        cfg, e = self.run_cfg, self.run_cfg["eval"]
        scalars = {}
        for mode in ("deterministic", "sampled"):
            out = evaluate(
                PolicyController.for_run(self.alg.get_policy(), cfg, sampled=mode == "sampled", seed=seed),
                world_of(cfg),
                trials=e["trials"],
                length=e["length"],
                seed=12345,
                device=cfg["device"],
            )
            scalars[f"Eval/{mode}_distance"] = out["summary"]["distance"]["mean"]
            scalars[f"Eval/{mode}_success"] = out["summary"]["success"]["mean"]
        return scalars

    # -- files ---------------------------------------------------------------------------------

    def state(self) -> dict:
        return {
            **self.alg.save(),
            "iteration": self.iterations_done,
            # what plain rsl-rl's OnPolicyRunner.load reads: a croprl checkpoint loads there as its own would
            "iter": self.iterations_done,
            "infos": None,
            "best_score": self.best_score,
            "env_steps": self.logger.tot_timesteps,
            "train_time_s": self.logger.tot_time,
            "config": self.run_cfg,
        }

    def _save_as(self, name: str) -> None:
        if self.writes:
            path = save_checkpoint(self.state(), self.run_dir / "checkpoints" / f"{name}.pt")
            if name == "latest":
                self._last_save = time.time()
            # as rsl-rl's own save: W&B and Neptune upload the checkpoint (TensorBoard keeps files only)
            self.logger.save_model(str(path), self.iterations_done)

    def save_policy(self) -> None:
        """The final actor: policy.pt; and the thread counts its updates ran at: torch_threads.yaml."""
        if self.writes:
            import yaml

            from croprl.deploy.atomic import write_text

            summary = self.update_threads.summary()
            write_text(self.run_dir / "torch_threads.yaml", yaml.safe_dump(summary, sort_keys=False))
            counts = ", ".join(f"{used} at {count}" for count, used in summary["updates_at"].items())
            print(f"PPO updates by PyTorch threads: {counts} ({self.run_dir / 'torch_threads.yaml'})", flush=True)
            save_checkpoint(
                {
                    "actor_state_dict": self.alg.get_policy().state_dict(),
                    "config": self.run_cfg,
                    "iteration": self.iterations_done,
                },
                self.run_dir / "policy.pt",
            )
