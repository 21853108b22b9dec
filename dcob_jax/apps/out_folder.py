"""A command's output folder (``--out``): writable, checked before any work, and held by one run
at a time (a lock file, released however the run ends)."""

from __future__ import annotations

import contextlib
import os
import tempfile

from dcob_jax.apps.common import UsageError


def check_out_dir(path: str, flag: str = "--out", create: bool = True) -> None:
    """``path`` is a folder this process can write in (made if missing), or a UsageError that
    says why not: a file, under a file, or not writable. ``create=False``: nothing is made; the
    nearest existing folder is probed instead (a check before other checks that may fail)."""
    full = os.path.abspath(path)
    probe = full
    while not os.path.exists(probe):  # the nearest existing ancestor
        parent = os.path.dirname(probe)
        if parent == probe:
            break
        probe = parent
    if not os.path.isdir(probe):
        if probe == full:
            raise UsageError(f"{flag}: {path!r} is a file; expected a folder")
        raise UsageError(f"{flag}: {path!r} cannot be a folder: {probe!r} is a file")
    try:
        if create:
            os.makedirs(full, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=full if create else probe, prefix=".write-test-"):
            pass
    except OSError as e:
        raise UsageError(f"{flag}: cannot write in {path!r} ({e.strerror or e})") from None


@contextlib.contextmanager
def out_dir_lock(out: str, name: str, prog: str, flag: str = "--out"):
    """Hold ``<out>/.<name>.lock`` for the run, so that a second run writing the same results (a
    command started twice, two parts given one folder) stops at once with one line instead of
    both overwriting each other's checkpoints. Released when the run ends, however it ends (the
    system drops the lock of a process that dies). Where ``fcntl`` is missing, no lock."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    path = os.path.join(out, f".{name}.lock")
    f = open(path, "a+")
    try:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.seek(0)
            holder = f.read().strip() or "?"
            raise UsageError(f"{flag}: another {prog} run (pid {holder}) is writing {name} results "
                             f"in {out!r}; wait for it to end, or give another {flag}") from None
        f.seek(0)
        f.truncate()
        f.write(f"{os.getpid()}\n")
        f.flush()
        yield
    finally:
        f.close()


def lock_holder(out: str, name: str) -> str | None:
    """The pid written in ``<out>/.<name>.lock`` while a live process holds it (see
    :func:`out_dir_lock`), else None. Takes the lock for an instant if it is free."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        return None
    path = os.path.join(out, f".{name}.lock")
    if not os.path.exists(path):
        return None
    with open(path, "a+") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.seek(0)
            return f.read().strip() or "?"
        fcntl.flock(f, fcntl.LOCK_UN)
    return None
