"""Deprecated home of the NGnet ``.dat`` format: use :mod:`dcob_jax.bf` (``load_ngnet``,
``save_ngnet``, ``NGnetUnits``, ...). Kept only until its importers move; to be deleted."""

from dcob_jax.bf.dat_format import format_ngnet, load_ngnet, parse_ngnet, save_ngnet  # noqa: F401
from dcob_jax.bf.units import NGnetUnits, units_from_basis  # noqa: F401
