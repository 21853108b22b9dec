"""The 5-DoF humanoid of paper section VI on MuJoCo MJX (JAX backend) or native MuJoCo, `humanoid.md`.

* :mod:`dcob_jax.humanoid.config` — :class:`HumanoidConfig` (no MuJoCo needed);
* :mod:`dcob_jax.humanoid.model` — the shipped MJCF (``humanoid.xml``), the configuration's
  physics flags and the names resolved to index arrays;
* :mod:`dcob_jax.humanoid.kinematics` — the state vector, the head's COM and the PD targets, in
  JAX;
* :mod:`dcob_jax.humanoid.env` — the crawling and jumping tasks as a
  :class:`dcob_jax.environment.Task` (one task step = one 5-ms control tick of 25 physics steps),
  on MJX (``make_task(cfg)``) or native MuJoCo (``make_task(cfg, backend='native', threads=N)``);
* :mod:`dcob_jax.humanoid.backends` — the physics backends' registry; the task around a
  backend's tick in :mod:`dcob_jax.humanoid.world`;
* :mod:`dcob_jax.humanoid.rewards` — the task's rewards, contact flags and end rules, pure
  functions of one world and one physics step shared by every engine;
* :mod:`dcob_jax.humanoid.mjx_tick` — the MJX model (MJX's JAX implementation) and its tick;
* :mod:`dcob_jax.humanoid.native` — the C-engine model in the formulation shared with MJX-JAX
  and the batched physics tick (``mujoco.rollout`` on a thread pool).

The names below are imported on first use, so ``dcob_jax.humanoid.config`` works without the
``mjx`` extra; the others need it (``pip install 'dcob_jax[mjx]'``).
"""

import importlib

_LAZY = {
    "HumanoidState": "world", "make_task": "env",
    "Physics": "mjx_tick", "initial_data": "mjx_tick", "make_physics": "mjx_tick",
    "physics_tick": "mjx_tick",
}

__all__ = sorted(_LAZY)


def __getattr__(name):
    if name in _LAZY:
        return getattr(importlib.import_module(f"dcob_jax.humanoid.{_LAZY[name]}"), name)
    raise AttributeError(f"module 'dcob_jax.humanoid' has no attribute {name!r}")
