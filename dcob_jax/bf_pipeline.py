"""Deprecated home of ``dcob-ngnet-em``: use :mod:`dcob_jax.bf.command`. Kept only until
``cli.py`` and the GPU scripts move; to be deleted."""

import sys

from dcob_jax.bf.command import main  # noqa: F401

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
