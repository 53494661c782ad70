"""Results written whole or not at all: temporary files beside their targets, synced, renamed over them.

A full disk, a read-only mount or a kill in the middle of a write then leaves the previous file (or
none) where a truncated one would have been, and the failure is one `WriteError` naming the target
and its cause. Standard library only: the robot (`croprl replay`) and the simulator's tools
(checkpoints, `croprl export`, eval, report, play, scan) write through it alike.

    with atomic_write("out/sweep.csv", "w", newline="") as handle:    # one file
        csv.writer(handle).writerows(rows)
    with AtomicFiles() as files:                                       # several, all synced, then renamed
        files.open("out/policy.onnx").write(model)
        config.write(files.path("out/policy.json"))                    # a writer that wants a path
"""

from __future__ import annotations

import contextlib
import errno
import os
import secrets
from collections.abc import Iterator
from pathlib import Path

# the causes that mean "this storage cannot take the write", whichever call reported them (EACCES and
# EPERM too, but reads raise those as well, so they do not make a line say "write")
FULL_OR_READ_ONLY = frozenset({errno.ENOSPC, errno.EROFS, errno.EDQUOT, errno.EFBIG})  # no read raises these


class WriteError(OSError):
    """A result that could not be written: `filename` is the target, `strerror` the cause. Whatever
    was at the target is as it was (`kept`: there was a file, and it is still there)."""

    kind = "file"  # what the note on a kept previous file calls it

    def __init__(self, code: int | None, cause: str, target: str | Path):
        super().__init__(code, cause, str(target))
        self.kept = Path(target).is_file()

    def __str__(self) -> str:
        text = f"cannot write {self.filename}: {self.strerror}"
        return f"{text}; the previous {self.kind} there is kept" if self.kept else text

    @classmethod
    def of(cls, error: OSError, target: str | Path) -> WriteError:
        # a library's own OSError (PIL's "encoder error", say) may carry a message but no errno
        return cls(error.errno, error.strerror or str(error) or type(error).__name__, target)


def failure_line(error: OSError, destination: str | Path | None = None) -> str:
    """The one line a command prints for an OSError: the path and the cause. `destination` is where
    the command writes, named when the error names no file (a bare write() on a full disk does not)."""
    if isinstance(error, WriteError):
        return str(error)
    path = error.filename or destination or "its output"
    cause = error.strerror or str(error) or type(error).__name__
    # EACCES and EPERM come from reads too (a world file nobody may read): only storage errors say "write"
    return f"cannot write {path}: {cause}" if error.errno in FULL_OR_READ_ONLY else f"{path}: {cause}"


def _create(target: Path, suffix: str) -> Path:
    """A new empty file beside `target`: `.NAME.XXXXXXXX.tmp[suffix]` (a run's start clears those its
    checkpoints/ holds after a kill, croprl.learn.runner; elsewhere a kill may leave one). os.open with 0o666,
    unlike mkstemp's 0o600, lets the umask decide, so the result is as readable as any other file the
    user writes (the robot's node may run as another user)."""
    target.parent.mkdir(parents=True, exist_ok=True)
    while True:
        path = target.parent / f".{target.name}.{secrets.token_hex(4)}.tmp{suffix}"
        try:
            os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
            return path
        except FileExistsError:
            continue


def _sync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class AtomicFiles:
    """Files staged as temporaries beside their targets. On a clean exit each is synced, then each is
    renamed over its target in the order staged (stage last the file that names the others, as
    policy.json names its model by hash); on any exception every temporary is removed and no target
    changes. The renames are one after another, not one atomic step: a rename that fails (or a machine
    that dies) between two leaves the earlier targets replaced. An OSError inside the block becomes a
    `WriteError` naming the target being written: the one whose temporary the error names, else the one
    staged last."""

    def __init__(self):
        self._staged: list[tuple[Path, Path]] = []  # (temporary, target)
        self._handles: dict[Path, object] = {}  # temporary -> its open handle

    def path(self, target: str | Path) -> Path:
        """A temporary path for `target`, ending in the target's suffix (tools pick the format by it)."""
        return self._stage(Path(target), Path(target).suffix)

    def open(self, target: str | Path, mode: str = "wb", **kwargs):
        """An open handle on a temporary for `target`; the block's end closes it."""
        temporary = self._stage(Path(target), "")
        try:
            self._handles[temporary] = open(temporary, mode, **kwargs)  # closed at the block's end
        except OSError as error:
            raise WriteError.of(error, target) from error
        return self._handles[temporary]

    def _stage(self, target: Path, suffix: str) -> Path:
        try:
            temporary = _create(target, suffix)
        except OSError as error:
            raise WriteError.of(error, target) from error
        self._staged.append((temporary, target))
        return temporary

    def __enter__(self) -> AtomicFiles:
        return self

    def __exit__(self, kind, error, traceback) -> bool:
        if error is None:
            try:
                self._commit()
            except BaseException:
                self._discard()
                raise
            return False
        unnamed = isinstance(error, OSError) and not isinstance(error, WriteError) and self._staged
        target = self._target_of(error) if unnamed else None
        self._discard()
        if target is not None:
            raise WriteError.of(error, target) from error
        return False

    def _target_of(self, error: OSError) -> Path:
        for temporary, target in self._staged:
            if error.filename is not None and Path(error.filename) in (temporary, target):
                return target
        return self._staged[-1][1]

    def _commit(self) -> None:
        for temporary, target in self._staged:
            try:
                if temporary in self._handles:
                    self._handles.pop(temporary).close()  # a full disk often shows only here, in the flush
                _sync(temporary)
            except OSError as error:
                raise WriteError.of(error, target) from error
        for temporary, target in self._staged:
            try:
                os.replace(temporary, target)
            except OSError as error:
                raise WriteError.of(error, target) from error
        for directory in dict.fromkeys(target.parent for _, target in self._staged):
            # a rename survives a power cut once its directory is synced; some file systems cannot
            # sync a directory, and the files are whole either way
            with contextlib.suppress(OSError):
                _sync(directory)
        self._staged.clear()

    def _discard(self) -> None:
        for handle in self._handles.values():
            with contextlib.suppress(OSError):
                handle.close()
        self._handles.clear()
        for temporary, _ in self._staged:
            with contextlib.suppress(OSError):
                temporary.unlink(missing_ok=True)
        self._staged.clear()


@contextlib.contextmanager
def atomic_write(target: str | Path, mode: str = "wb", **kwargs) -> Iterator:
    """One file, written through the handle this yields; the target changes only if the block ends cleanly."""
    with AtomicFiles() as files:
        yield files.open(target, mode, **kwargs)


def write_bytes(target: str | Path, data: bytes) -> Path:
    with atomic_write(target) as handle:
        handle.write(data)
    return Path(target)


def write_text(target: str | Path, text: str) -> Path:
    with atomic_write(target, "w", encoding="utf-8") as handle:
        handle.write(text)
    return Path(target)


def check_writable(target: str | Path, what: str = "output") -> Path:
    """Before a long computation: `target`'s directory exists (made if missing) and takes a new file,
    so that a result is not computed only to be lost. Only creating a file tells (root ignores
    permission bits). A full disk can still fail the write itself, which then leaves nothing behind."""
    target = Path(target)
    if target.is_dir():
        raise ValueError(f"{what} {target} is a directory: give a file path")
    try:
        _create(target, "").unlink()
    except OSError as error:
        raise WriteError.of(error, target) from error
    return target
