"""The 5-DoF humanoid of paper section VI on MuJoCo MJX (JAX backend), `humanoid.md`.

* :mod:`dcob_jax.humanoid.model` — the shipped MJCF (``humanoid.xml``), the configuration's
  physics flags, the MJX model (``impl='jax'``) and the names resolved to index arrays;
* :mod:`dcob_jax.humanoid.env` — the crawling and jumping tasks as a
  :class:`dcob_jax.environment.Task` (one task step = one 5-ms control tick of 25 physics steps).
"""

from dcob_jax.humanoid.env import HumanoidState, make_task, table_mode
from dcob_jax.humanoid.model import Physics, initial_data, make_physics, physics_tick

__all__ = ["HumanoidState", "Physics", "initial_data", "make_physics", "make_task", "physics_tick",
           "table_mode"]
