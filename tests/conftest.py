"""Shared test set-up: JAX's persistent compilation cache and the optional shared/ data."""

import os
import pathlib

import jax
import pytest

import dcob_jax

# bitwise batch invariance on the CPU (vmapped equals looped): before any JAX computation
dcob_jax.cpu_batch_invariance()

ROOT = pathlib.Path(__file__).resolve().parents[1]
# MJX programs take about a minute each to compile on a small CPU; cache them across runs.
jax.config.update("jax_compilation_cache_dir", os.environ.get("DCOB_JAX_CACHE", str(ROOT / ".jax_cache")))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)

SHARED = pathlib.Path(os.environ.get("DCOB_SHARED", ROOT.parent / "shared"))
REFERENCE_DAT = SHARED / "reference" / "ngnet222g.dat"


@pytest.fixture(scope="session")
def reference_dat():
    """Path of the original-format reference BF file; tests using it skip when it is absent."""
    if not REFERENCE_DAT.exists():
        pytest.skip(f"reference file not available at {REFERENCE_DAT}")
    return REFERENCE_DAT
