"""Experiments whose metadata and fingerprint were recorded before the task and action-set
registries (tests/data/experiment_metadata.json, written by
tests/scripts/record_experiment_metadata.py at commit cf5fd54): name -> a function building the
experiment. tests/test_registry.py builds them again and compares by value."""

from e1_cases import _small_humanoid_basis


def _nav_default():
    from dcob_jax.experiments import nav_experiment
    return nav_experiment("paper", seeds=2, episodes=10)


def _nav_skyai():
    from dcob_jax.experiments import nav_experiment
    from dcob_jax.presets import nav_config
    cfg = nav_config("skyai", gamma=0.95, radial_steps=7)
    return nav_experiment(cfg, action_sets=["dcob", " r8 ", "R3"], seeds=[1, 4], episodes=12,
                          episodes_in_flight=2)


def _nav_names_text():
    from dcob_jax.experiments import nav_experiment
    return nav_experiment("paper", action_sets="R16,DCOB", seeds=1, episodes=3, bf="grid:3")


def _crawl_native():
    from dcob_jax.experiments import humanoid_experiment
    return humanoid_experiment("crawl", seeds=2, bf=_small_humanoid_basis(), backend="native",
                               threads=2, decisions="gathered")


def _jump_skyai_long_run():
    from dcob_jax.experiments import humanoid_experiment
    from dcob_jax.presets import LONG_RUN, humanoid_config
    cfg = humanoid_config("jump", "skyai", **LONG_RUN, gamma=0.8)
    return humanoid_experiment(cfg, action_sets=["DCOB", "grid3"], seeds=1, backend="native",
                               decisions="batched", episodes_in_flight=3)


def _crawl_mjx_two_steps():
    from dcob_jax.experiments import humanoid_experiment
    return humanoid_experiment("crawl", preset="skyai", action_sets=["GRID5"], seeds=1,
                               episodes=4, bf=_small_humanoid_basis(), decisions="batched",
                               **{"steps_per_slot": 2})


CASES = {
    "nav_default": _nav_default,
    "nav_skyai": _nav_skyai,
    "nav_names_text": _nav_names_text,
    "crawl_native": _crawl_native,
    "jump_skyai_long_run": _jump_skyai_long_run,
    "crawl_mjx_two_steps": _crawl_mjx_two_steps,
}
