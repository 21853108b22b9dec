"""The learners of a run on the device (:class:`DeviceBatch`): their rows of the host state,
sharded over a mesh if there is one, gathered into a smaller batch as learners finish; and one
ahead-of-time compile of the chunk per batch size (:class:`ChunkCompiler`). Driven by
:func:`dcob_jax.runner.host.run`."""

from __future__ import annotations

import time
from typing import Callable

import jax
import numpy as np

from dcob_jax.runner.experiment import LEARNER_AXIS
from dcob_jax.runner.loop import batched_chunk


class DeviceBatch:
    """The learners on the device: their rows of the host state at ``positions`` (``is_pad``:
    inert copies), sharded over the mesh if there is one."""

    def __init__(self, program, full, inputs, positions, is_pad, shared, mesh):
        self.inputs, self.mesh = inputs, mesh
        self.positions, self.is_pad = positions, is_pad
        self.sharding = None if mesh is None else jax.sharding.NamedSharding(
            mesh, jax.sharding.PartitionSpec(LEARNER_AXIS))
        self.shared = shared if mesh is None else jax.device_put(
            shared, jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec()))
        self.live_fn = jax.jit(jax.vmap(program.live))
        self._load(full)

    def _load(self, full):
        put = ((lambda t: jax.device_put(t)) if self.mesh is None
               else (lambda t: jax.device_put(t, self.sharding)))
        self.state, self.hyper, self.aset = (put(_gather(t, self.positions)) for t in
                                             (full, self.inputs[1], self.inputs[2]))

    @property
    def size(self) -> int:
        return int(self.positions.shape[0])

    def args(self):
        return self.state, self.hyper, self.aset, self.shared

    def live(self) -> np.ndarray:
        return np.asarray(jax.device_get(self.live_fn(self.state))) & ~self.is_pad

    def run(self, fn) -> np.ndarray:
        """One chunk; returns the rows' completed episodes (which waits for the chunk)."""
        self.state = fn(*self.args())
        return np.asarray(jax.device_get(self.state.learner.n_eps))

    def scatter_into(self, full) -> None:
        _scatter(full, jax.device_get(self.state), self.positions, ~self.is_pad)

    def compact(self, live_b, n_learners: int, multiple: int, minimum: int, full) -> None:
        """Once at most half of the rows are live, gather the live learners into a smaller batch
        (padded with a finished learner, which stays inert)."""
        b_new = bucket(int(live_b.sum()), self.size, multiple, minimum)
        if b_new >= self.size:
            return
        self.scatter_into(full)
        live_idx = self.positions[live_b]
        spare = np.flatnonzero(~np.isin(np.arange(n_learners), live_idx))[0]  # a finished one
        self.positions = np.concatenate([live_idx, np.full(b_new - live_idx.size, spare)])
        self.is_pad = np.arange(b_new) >= live_idx.size
        self._load(full)


class ChunkCompiler:
    """One ahead-of-time compile of the chunk per batch size; ``seconds``: compile time, kept
    apart from the running time."""

    def __init__(self, program, ticks_per_chunk: int, mesh):
        self.program, self.ticks, self.mesh = program, ticks_per_chunk, mesh
        self.compiled: dict[int, Callable] = {}
        self.seconds = 0.0

    def __call__(self, b: int, args):
        if b not in self.compiled:
            tc = time.perf_counter()
            self.compiled[b] = batched_chunk(self.program, self.ticks,
                                             mesh=self.mesh).lower(*args).compile()
            self.seconds += time.perf_counter() - tc
        return self.compiled[b]


def bucket(live: int, current: int, multiple: int, minimum: int) -> int:
    """The batch size for ``live`` learners: shrink (to a power of two, a multiple of
    ``multiple``, at least ``minimum``) only once at most half of the current batch is live."""
    if live > current // 2:
        return current
    b = 1
    while b < max(live, minimum):
        b *= 2
    b = -(-b // multiple) * multiple
    return min(b, current)


def _gather(tree, idx):
    return jax.tree.map(lambda a: np.asarray(a)[idx], tree)


def _scatter(full, batch, positions, keep) -> None:
    """Write the batch rows that are real learners (not pads) back into the host-side state."""
    for f, b in zip(jax.tree.leaves(full), jax.tree.leaves(batch)):
        f[positions[keep]] = np.asarray(b)[keep]
