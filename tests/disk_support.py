"""A disk that fails where a test says: `os` as croprl.deploy.atomic (the one writer of results) sees it."""

from __future__ import annotations

import os
import types


def failing_os(cause: int, call: str, only: str = "") -> types.ModuleType:
    """`os` as croprl.deploy.atomic sees it, its `call` failing with `cause` (for the files whose name contains
    `only`): fsync as on a full disk (the data never lands), open(O_CREAT) as on a read-only one, replace."""
    fake = types.ModuleType("os")
    fake.__dict__.update(vars(os))
    real = getattr(os, call)

    def failing(*args, **kwargs):
        path = os.readlink(f"/proc/self/fd/{args[0]}") if call == "fsync" else os.fspath(args[0])
        if (call != "open" or args[1] & os.O_CREAT) and only in os.path.basename(path):
            raise OSError(cause, os.strerror(cause), path)
        return real(*args, **kwargs)

    setattr(fake, call, failing)
    return fake
