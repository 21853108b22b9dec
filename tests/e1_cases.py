"""The short runs whose E = 1 outputs were recorded before the episodes-in-flight change
(tests/data/e1_*.npz, written by tests/scripts/record_e1_reference.py): name -> (make the
experiment, keyword arguments of runner.run)."""

import numpy as np


def _small_humanoid_basis(k=12, seed=0):
    from dcob_jax.ngnet import make_basis_set

    rng = np.random.default_rng(seed)
    x0 = np.zeros(21)
    x0[0], x0[1] = 0.242095, 1.0
    scale = np.r_[0.05, [0.1] * 4, [0.5] * 5, [0.3] * 3, [1.0] * 3, [2.0] * 5]
    mu = x0 + rng.normal(size=(k, 21)) * scale
    return make_basis_set(mu, np.stack([np.diag(1 / scale ** 2)] * k))


def _nav():
    from dcob_jax.experiments import nav_experiment
    return nav_experiment("paper", action_sets=["DCOB", "R4", "R16"], seeds=3, episodes=60)


def _nav_skyai():
    from dcob_jax.experiments import nav_experiment
    return nav_experiment("skyai", action_sets=["DCOB", "R8"], seeds=2, episodes=40)


def _fig4():
    from dcob_jax.experiments import nav_experiment
    return nav_experiment("paper", seeds=3, episodes=100)


def _humanoid(task):
    def make():
        from dcob_jax.experiments import humanoid_experiment
        from dcob_jax.presets import humanoid_config
        # self_collision='all' and contact='legacy': the defaults when the references were
        # recorded (now 'pairs' and 'calibrated')
        cfg = humanoid_config(task, "paper", self_collision="all", contact="legacy",
                              **{f"{task}_time_limit_s": 0.3})
        return humanoid_experiment(cfg, seeds=1, episodes=2, bf=_small_humanoid_basis())
    return make


CASES = {
    "nav": (_nav, dict(ticks_per_chunk=150)),
    "nav_skyai": (_nav_skyai, dict(ticks_per_chunk=400)),
    "fig4": (_fig4, dict(ticks_per_chunk=4000)),
    "crawl": (_humanoid("crawl"), dict(ticks_per_chunk=40)),
    "jump": (_humanoid("jump"), dict(ticks_per_chunk=40)),
}
