"""The ODE reference of the humanoid (issue 26): a validation tool, not a learning backend.

:mod:`benchmarks.ode.reference` compiles ``humanoid_ode.c`` against the system's libode (Debian
``libode-dev``, double precision) at first use and runs command sequences on it;
:mod:`benchmarks.ode.mujoco_run` runs the same sequences on our MuJoCo model and
:mod:`benchmarks.ode.metrics` turns either engine's per-step records into the comparison's
numbers. Nothing in ``dcob_jax`` imports this package."""
