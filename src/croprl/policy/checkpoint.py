"""Checkpoints: written atomically, read without unpickling arbitrary objects.

A checkpoint is a plain dict of tensors, numbers, strings, lists and dicts (rsl-rl's state dicts, the
iteration, the run's config). It is written through `croprl.deploy.atomic` (a temporary file beside
the target, synced and renamed over it), so a run killed at any moment or a disk that fills leaves
the previous checkpoint intact; it is read with `torch.load(weights_only=True)`, so a file someone
handed you cannot run code.
"""

from __future__ import annotations

import io
from pathlib import Path

import torch

from croprl.deploy.atomic import WriteError, atomic_write

FORMAT = "croprl-checkpoint-1"


class CheckpointError(ValueError):
    """A file that is not a readable croprl checkpoint."""


class CheckpointWriteError(WriteError, CheckpointError):
    """A checkpoint that could not be written (an OSError, as every failed write, and a CheckpointError
    for the callers that catch those); the previous checkpoint at its path is kept."""

    kind = "checkpoint"


def save_checkpoint(payload: dict, path: str | Path) -> Path:
    path = Path(path)
    try:
        with atomic_write(path) as handle:
            # serialized in memory first: torch reports a failed write to a file as a RuntimeError that
            # has lost its cause, while the handle's own write raises the OSError (ENOSPC, EROFS, ...)
            buffer = io.BytesIO()
            torch.save({"format": FORMAT, **payload}, buffer)
            handle.write(buffer.getbuffer())
    except WriteError as error:
        raise CheckpointWriteError(error.errno, error.strerror, error.filename) from error
    return path


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict:
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    if path.stat().st_size == 0:
        raise CheckpointError(f"{path} is empty (0 bytes): not a croprl checkpoint")
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as error:  # corrupt, truncated, or pickles objects we refuse to build
        raise CheckpointError(
            f"{path} is not a readable croprl checkpoint ({type(error).__name__}: {_first_line(error)})"
        ) from error
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a croprl checkpoint (no '{FORMAT}' marker)")
    return payload


def _first_line(error: BaseException) -> str:
    lines = str(error).splitlines()
    return lines[0][:200] if lines else "no message"
