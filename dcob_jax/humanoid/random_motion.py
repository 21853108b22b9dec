"""Deprecated home of the random-motion data: use :mod:`dcob_jax.bf.random_motion`. Kept only
until ``benchmarks/humanoid_throughput.py`` moves; to be deleted."""

from dcob_jax.bf.random_motion import *  # noqa: F401,F403
from dcob_jax.bf.random_motion import joint_ranges, make_collector, native_replay, to_samples  # noqa: F401
