"""The ODE reference of the humanoid (benchmarks/ode, issue 26): built from the spec, it stands,
reproduces the spec's neck-step vectors with its PD inside the LCP, and a recorded random
sequence. Skipped where libode (Debian libode-dev) or gcc is absent; .ci/run installs it."""

import math
import os

import numpy as np
import pytest

from benchmarks.ode import commands, metrics, reference

OK, WHY = reference.available()
pytestmark = pytest.mark.skipif(not OK, reason=f"ODE reference unavailable: {WHY}")
DATA = os.path.join(os.path.dirname(__file__), "data")


def _neck_step_targets():
    tg = np.zeros((200, 17))
    tg[20:, [1, 4]] = 1.0
    tg[20:, [3, 6]] = 0.8
    tg[20:, 0] = 0.5
    return tg


def test_mass_properties_match_the_spec():
    i = reference.info()
    assert abs(i["mass"] - 1.199999) < 1e-9
    np.testing.assert_allclose(i["com"], (0.000803, 0.0, 0.173701), atol=1e-6)
    # §3.4's principal inertias of the torso, head and feet (the same formulas as MuJoCo's)
    np.testing.assert_allclose(i["link_inertia"][0], (5.872e-4, 2.982e-4, 3.703e-4), rtol=1e-3)
    np.testing.assert_allclose(i["link_inertia"][1], (8.70e-6, 1.412e-5, 9.27e-6), rtol=2e-3)
    np.testing.assert_allclose(i["link_inertia"][12], (2.146e-5, 5.117e-5, 6.492e-5), rtol=1e-3)
    np.testing.assert_allclose(i["link_inertia"][9], (2.96e-5, 2.96e-5, 1.69e-5), rtol=2e-3)


def test_stands_still_one_second_on_both_soles():
    rec = reference.run(np.zeros((200, 17)))
    assert rec["steps"] == 5000
    assert abs(rec["pos"][-1, 2] - 0.242093) < 2e-6  # torso COM z (issue 26's measurement)
    assert abs(rec["pos"][-1, 0]) < 1e-3
    assert np.abs(rec["qd"]).max() < 0.02
    touched = np.nonzero(rec["floor"].any(axis=0))[0]
    assert list(touched) == [12, 17]  # both soles, nothing else, at every step
    assert rec["floor"][:, [12, 17]].all()
    assert (rec["nfoot"][-1] == 4).all() and rec["ncon"][:, 1].max() == 0  # no self contact
    filt = metrics.contact_filter(rec["floor"])
    assert (filt[:, [12, 17]] > 0.1).all() and not (filt[:, [0, 1]] > 0.1).any()
    assert rec["slip"].sum() < 1e-4


def test_implicit_pd_reproduces_the_neck_step_vector():
    """§14.3: MJX-JAX's implicit-damping response 0.134181, 0.356786, 0.469983; ODE's motor
    row with CFM = 1/K_d gives the same first-order lag (τ = K_d/K_p = 0.32 s) to 5·10⁻⁵."""
    rec = reference.run(_neck_step_targets())
    q = rec["q"][:, 0]
    np.testing.assert_allclose([q[999], q[2499], q[4999]], (0.134181, 0.356786, 0.469983),
                               atol=5e-5)
    assert abs(np.abs(rec["qd"]).max() - 3.08) < 0.01
    sign = np.sign(rec["tau"][600:700, 0])
    assert (np.diff(sign) != 0).sum() == 0


def test_explicit_pd_matches_the_skyai_vector_and_paper_gains_collapse():
    kw = dict(pd="explicit", kp=2.5, kd=0.08, torque_limit=1.029)
    rec = reference.run(_neck_step_targets(), **kw)
    q = rec["q"][:, 0]
    np.testing.assert_allclose([q[999], q[2499], q[4999]], (0.478476, 0.499663, 0.499911),
                               atol=2e-6)
    assert rec["tau"][500, 0] == pytest.approx(1.029)
    # the paper's gains applied as explicit torques (the original's way) do not stand
    fallen = reference.run(np.zeros((200, 17)), pd="explicit")
    assert fallen["pos"][-1, 2] < 0.1


def test_recorded_random_sequence():
    z = np.load(os.path.join(DATA, "ode_grid3_seed1.npz"))
    tg, st = commands.random_grid3(1, 1.0)
    np.testing.assert_array_equal(tg, z["targets"])
    np.testing.assert_array_equal(st, z["starts"])
    rec = reference.run(tg)
    ticks = np.arange(24, rec["steps"], 25)
    np.testing.assert_allclose(rec["pos"][ticks], z["torso"], atol=1e-5)
    np.testing.assert_allclose(rec["q"][ticks], z["q"], atol=1e-4)
    np.testing.assert_array_equal(rec["floor"].any(axis=0), z["floor_any"])


def test_bad_parameters_name_themselves():
    with pytest.raises(ValueError, match="pd"):
        reference.params(pd="magic")
    with pytest.raises(ValueError, match="frobnicate"):
        reference.params(frobnicate=1)
    with pytest.raises(ValueError, match="targets"):
        reference.run(np.zeros((3, 5)))


def test_crosscheck_flags_fail_in_one_line():
    from benchmarks import ode_crosscheck

    for argv, flag in ((["--engines", "bullet"], "--engines"), (["--sequences", "x"],
                       "--sequences"), (["--contact", "soft"], "--contact"),
                       (["--seed", "3"], "--theta/--seed")):
        with pytest.raises(SystemExit) as e:
            ode_crosscheck.main(argv)
        msg = str(e.value)
        assert msg.startswith(f"error: {flag}") and "\n" not in msg


def test_filter_matches_the_spec_vectors():
    raw = np.zeros((500, 1))
    raw[1:] = 1.0  # rest at step 0 (initialisation with 0), then contact
    v = metrics.contact_filter(raw)[:, 0]
    assert v[10] == pytest.approx(0.008176, abs=1e-6)
    assert v[40] == pytest.approx(0.103225, abs=1e-6) and v[39] < 0.1
    assert math.isclose(metrics.FILTER_A, 0.012487743, abs_tol=1e-9)
