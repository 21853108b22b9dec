"""Benchmarks, run from the repository root as modules: ``python -m benchmarks.fig4_time`` (and
``nav_throughput``, ``humanoid_throughput``, ``humanoid_native``, ``device_scaling``). They share
one timer, :mod:`benchmarks.common`; results are JSON lines under ``benchmarks/results/``."""
