"""The humanoid's physics backends: one registry entry per engine that runs the task's tick.

A backend is one module beside this one with a function ``make_task(cfg, phys, threads) -> Task``:
the crawl or jump task of ``cfg`` (:class:`~dcob_jax.environment.Task`) whose ``step`` runs the
tick's physics steps on that engine, built from the shared pieces of
:mod:`dcob_jax.humanoid.world` (state, tick start and end, rewards, reset/observe) — plus one
:class:`Backend` line in :data:`BACKENDS`. Every reader goes through the registry: the task
factory (:func:`dcob_jax.humanoid.env.make_task`), the experiments' check, the random-motion
data (:mod:`dcob_jax.bf.random_motion`), replays, the command lines' choices and help, and the
runner's remaining-time estimate (``Task.fixed_cost_share``, set from the record).

This module imports nothing heavy (command-line parsers read it for ``--help``); a backend's
module is imported when its first task is built.
"""

from __future__ import annotations

import importlib
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from dcob_jax.environment import Task
    from dcob_jax.humanoid.config import HumanoidConfig


@dataclass(frozen=True)
class Backend:
    """One physics engine of the humanoid task.

    name:             the value of ``backend=`` / ``--backend`` (recorded in the run's metadata)
    summary:          one line for ``--help``
    module:           the module whose ``make_task(cfg, phys, threads)`` builds the task on it
    uses_threads:     the engine runs a batch on ``threads`` CPU threads (others ignore it)
    fixed_cost_share: c0/c1 of its tick's wall time c0 + c1·n with n learners still running
                      (measured; :func:`dcob_jax.runner.progress.tail_eta_s`); ∞: a tick costs
                      the same however many run (a batched JAX program steps its whole batch)
    """

    name: str
    summary: str
    module: str
    uses_threads: bool
    fixed_cost_share: float = math.inf

    def make_task(self, cfg: HumanoidConfig, phys=None, threads: int = 1) -> Task:
        """The task of ``cfg`` on this engine (``phys``: a prebuilt model the engine may share,
        such as :func:`dcob_jax.humanoid.mjx_tick.make_physics`'s; engines that build their own
        ignore it)."""
        build = importlib.import_module(self.module).make_task
        return build(cfg, phys, threads)._replace(fixed_cost_share=self.fixed_cost_share)


BACKENDS: dict[str, Backend] = {b.name: b for b in (
    Backend("mjx", "MJX-JAX on the device JAX uses (the GPU's engine)",
            "dcob_jax.humanoid.mjx_tick", uses_threads=False),
    # ≈ 2 ms per tick whatever the batch plus ≈ 0.5 ms per learner on the 2-core CPU
    # (docs/humanoid_throughput.md, "The tail of a run")
    Backend("native", "C MuJoCo in the formulation shared with MJX-JAX, the batch on --threads "
            "CPU threads (the CPU's engine)",
            "dcob_jax.humanoid.native", uses_threads=True, fixed_cost_share=4.0),
)}


def backend(name, *, param: str = "backend") -> Backend:
    """The registered backend ``name``; ValueError naming ``param`` for any other value."""
    if not isinstance(name, str) or name not in BACKENDS:
        raise ValueError(f"{param}: got {name!r}; allowed values are {', '.join(BACKENDS)}")
    return BACKENDS[name]
