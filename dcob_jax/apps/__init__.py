"""The command-line tools, the package's top floor: the console scripts ``dcob-nav``
(:mod:`~dcob_jax.apps.nav`), ``dcob-humanoid`` (:mod:`~dcob_jax.apps.humanoid`, its ``--parts``
in :mod:`~dcob_jax.apps.parts`), ``dcob-ngnet-em`` (:mod:`~dcob_jax.apps.ngnet_em`),
``dcob-replay`` (:mod:`~dcob_jax.apps.replay`) and ``dcob-merge`` (:mod:`~dcob_jax.apps.merge`);
what they share is in :mod:`~dcob_jax.apps.common` (one-line usage errors, the parser and help
layout, argument types, the quiet MJX import, the JAX start-up), :mod:`~dcob_jax.apps.cpus` (CPU
pinning), :mod:`~dcob_jax.apps.out_folder` (the ``--out`` check and lock) and
:mod:`~dcob_jax.apps.runs` (running, reporting and claiming the output folder of a learning run).
A module here may import any module of the package; no module below imports ``dcob_jax.apps``.
"""
