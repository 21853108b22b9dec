"""CPU pinning of a command (``--cpus``): the CPUs this process may use, and confining it and
every thread it has or starts to some of them, before JAX starts its CPU backend."""

from __future__ import annotations

import contextlib
import os

from dcob_jax.apps.common import UsageError, compact


def usable_cpus() -> list[int]:
    """The CPUs this process may run on (``--cpus``, ``taskset``), else all of the machine's."""
    if hasattr(os, "sched_getaffinity"):
        return sorted(os.sched_getaffinity(0))
    return list(range(os.cpu_count() or 1))


def pin_cpus(cpus: list[int] | None, flag: str = "--cpus") -> None:
    """Confine this process, every thread it has and every thread it starts, to ``cpus``, before
    JAX starts its CPU backend: XLA sizes its thread pool to the CPUs a process may run on, so a
    process pinned to one core gets a one-thread pool. That is what one-process-per-core figure
    parts want: unpinned, each process keeps a pool as wide as the machine and the pools of the
    processes contend for the same cores (measured in docs/humanoid_throughput.md, "Pinning a
    part to its core"). ``None``: leave the affinity as it is. Linux only (``taskset`` is the same
    from outside)."""
    if cpus is None:
        return
    if not hasattr(os, "sched_setaffinity"):
        raise UsageError(f"{flag}: this platform cannot pin a process to CPUs (Linux only); "
                         f"leave {flag} out")
    allowed = os.sched_getaffinity(0)
    missing = sorted(set(cpus) - allowed)
    if missing:
        raise UsageError(f"{flag}: got {compact(cpus)}; CPU {compact(missing)} is not one this "
                         f"process may run on; allowed: {compact(allowed)}")
    set_every_thread(cpus)  # threads already started (e.g. a BLAS pool) keep their mask otherwise
    os.sched_setaffinity(0, cpus)


def set_every_thread(cpus) -> None:
    """Give every thread of this process the CPU set ``cpus`` (Linux)."""
    tids = [0]
    with contextlib.suppress(OSError):
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    for tid in tids:
        with contextlib.suppress(OSError):  # a thread that ended meanwhile
            os.sched_setaffinity(tid, cpus)


@contextlib.contextmanager
def pinned_cpus(cpus: list[int] | None, flag: str = "--cpus"):
    """``pin_cpus`` for the length of a command run in this process: every thread gets back the
    CPUs it had when the command ends, by an error or not (a caller in the same process, a test
    or a notebook, is not left pinned to the command's cores)."""
    if cpus is None or not hasattr(os, "sched_getaffinity"):
        pin_cpus(cpus, flag)
        yield
        return
    before = os.sched_getaffinity(0)
    pin_cpus(cpus, flag)
    try:
        yield
    finally:
        set_every_thread(before)  # the threads started meanwhile (XLA's pool) too
