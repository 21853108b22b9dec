"""The acceptance checks and reports of `ngnet_em.md` §6.8 for a generated humanoid BF set, on
held-out states: Σ_k symmetric positive definite within the clips, Σ_k φ_k = 1, coverage and
silent units, the nearest-BF distances d_n, D_n and the DCOB durations at the standing state x(0).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from dcob_jax import action_sets as asets
from dcob_jax.dcob import nearest_bf_distances
from dcob_jax.ngnet import features, log_gaussians, to_device

INTERVALS = (0.075, 0.1, 0.2)


def diagnostics(units, data, preset: str) -> dict:
    """The checks and reports of §6.8 for ``units`` (NGnetUnits) on ``data.x_val`` (held-out
    states, (T_val, 21)); a JSON-ready dict. ``preset`` is not used by the checks."""
    basis = units.basis_set()
    m = basis.num_units
    eig = np.linalg.eigvalsh(basis.sigma)
    out = dict(num_units=m, sigma_eig_min=float(eig.min()), sigma_eig_max=float(eig.max()),
               sigma_symmetric=bool(np.allclose(basis.sigma, np.swapaxes(basis.sigma, 1, 2))))
    with jax.enable_x64(True):
        b64 = to_device(basis, jnp.float64)
        phi = jax.jit(jax.vmap(lambda x: features(b64, x)))
        xv = jnp.asarray(data.x_val)
        ph = np.concatenate([np.asarray(phi(xv[i:i + 4096])) for i in range(0, xv.shape[0], 4096)])
        lg = jax.jit(jax.vmap(lambda x: log_gaussians(b64, x)))
        ll_x = np.concatenate([np.asarray(jax.nn.logsumexp(lg(xv[i:i + 4096]), axis=1))
                               for i in range(0, xv.shape[0], 4096)]) - np.log(m)
    winners = np.bincount(np.argmax(ph, 1), minlength=m)
    out.update(
        phi_sum_max_abs_err=float(np.max(np.abs(ph.sum(1) - 1))),
        coverage_max_phi_gt_0p5=float(np.mean(ph.max(1) > 0.5)),
        mean_max_phi=float(np.mean(ph.max(1))),
        silent_units=int(np.sum(winners == 0)), silent_fraction=float(np.mean(winners == 0)),
        val_input_log_density_per_sample=float(np.mean(ll_x)))
    d_n = nearest_bf_distances(basis, "l2")
    out["d_n"] = dict(min=float(d_n.min()), median=float(np.median(d_n)), max=float(d_n.max()),
                      quartiles=np.percentile(d_n, [25, 50, 75]).tolist())
    # DCOB durations from the standing state x(0) over the 3M actions
    x0 = np.zeros(21)
    x0[0], x0[1] = 0.242095, 1.0
    st = asets.ActionStatics((5, 6, 7, 8, 9), (16, 17, 18, 19, 20), 0.005, "l2", 1)
    bundle = asets.build_action_sets([asets.DCOBSet(INTERVALS)], basis, d_n, st)
    with jax.enable_x64(True):
        p = asets.ActionSetParams(*(jnp.asarray(v[0]) for v in bundle.params))
        geom = asets.ActionData(jnp.asarray(basis.mu), jnp.asarray(d_n), jnp.asarray(bundle.tables))
        x = jnp.asarray(x0)
        f0 = features(to_device(basis, jnp.float64), x)
        n = np.asarray(jax.vmap(lambda a: asets.plan_action(geom, p, st, x, f0, a).n_steps)(
            jnp.arange(3 * m)))
        out["D_n_at_x0"] = float(jnp.dot(jnp.asarray(d_n), f0))
    out["durations_from_x0_ticks"] = dict(
        min=int(n.min()), median=float(np.median(n)), max=int(n.max()),
        one_tick_fraction=float(np.mean(n == 1)), histogram=np.bincount(n).tolist())
    out["max_action_ticks_bound"] = bundle.max_steps
    return out
