"""The contact formulation setting (HumanoidConfig.contact, issue 26): 'legacy' is the model of
every committed figure, unchanged; 'calibrated' carries the PD's implicit damping into the
constraint solve (hinge armature δt·K_d) and is bit for bit the legacy step where no contact is
active."""

import mujoco
import numpy as np
import pytest

from dcob_jax.humanoid import model as hm
from dcob_jax.humanoid import mjx_tick as hx
from dcob_jax.humanoid import native
from dcob_jax.presets import humanoid_config, to_dict
from dcob_jax.results.learners import config_from_dict


def _rollout(m, ticks=60, seed=0):
    d = mujoco.MjData(m)
    lay = native.layout(m)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(ticks):
        d.ctrl[:] = 0.0
        d.ctrl[lay.act_pd] = rng.uniform(-1, 1, 17)
        for _ in range(25):
            mujoco.mj_step(m, d)
        out.append(d.qpos.copy())
    return np.array(out)


def test_new_runs_are_calibrated_and_old_configs_read_as_legacy():
    cfg = humanoid_config("crawl", "paper")
    assert cfg.contact == "calibrated"  # the default for new runs
    assert humanoid_config("crawl", "skyai").contact == "legacy"  # not calibrated for skyai yet
    d = to_dict(cfg)
    d.pop("contact")  # a result file written before the field existed
    assert config_from_dict(d).contact == "legacy"
    assert config_from_dict(to_dict(cfg)).contact == "calibrated"


def test_legacy_model_is_todays_model():
    m = native.native_model(humanoid_config("crawl", "paper", contact="legacy"))
    assert m.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL and m.opt.impratio == 1.0
    assert not m.dof_armature.any()
    assert not m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_EULERDAMP
    assert np.all(m.geom_friction[:, 0] == 2.0) and np.all(m.pair_friction[:, :2] == 2.0)
    assert np.all(m.pair_solreffriction == 0.0)


def test_calibrated_model_fields():
    cfg = humanoid_config("crawl", "paper", contact="calibrated")
    s = hm.CONTACT_SETTINGS["calibrated"]
    for m in (native.native_model(cfg), hm.load_model(cfg)):
        hinge = m.jnt_dofadr[m.jnt_type == mujoco.mjtJoint.mjJNT_HINGE]
        np.testing.assert_allclose(m.dof_armature[hinge], cfg.physics_dt * cfg.kd)
        assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
        assert m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC and m.opt.impratio == s["impratio"]
        assert np.all(m.pair_friction[:, :2] == s["friction"])
        np.testing.assert_array_equal(m.pair_solreffriction,
                                      np.broadcast_to(s["solreffriction"], (m.npair, 2)))
    mjx_model = hm.load_model(cfg)
    assert not mjx_model.dof_damping.any()  # MJX: armature alone, no damping to cancel


def test_calibrated_equals_legacy_bitwise_without_contacts():
    """The armature route changes only what the constraint solve sees: with contacts off,
    0.3 s of random targets give bitwise the legacy trajectory (joint limits stay on)."""
    ms = [native.native_model(humanoid_config("crawl", "paper", contact=c))
          for c in ("legacy", "calibrated")]
    for m in ms:
        m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    a, b = (_rollout(m) for m in ms)
    assert np.abs(a[-1] - a[0]).max() > 0.05  # it moved
    np.testing.assert_array_equal(a, b)


def test_calibrated_holds_the_feet_where_legacy_slides():
    """A fall from standing (the defect of issue 26): legacy's feet slide on landing, the
    calibrated contacts keep the sole corners within 2 mm per 2 s (the issue's target)."""
    from benchmarks.ode import commands, metrics, mujoco_run

    tg, st = commands.random_grid3(1, 1.0)
    slip = {}
    for c in ("legacy", "calibrated"):
        cfg = humanoid_config("crawl", "paper", contact=c)
        slip[c] = metrics.summarise(mujoco_run.run(cfg, tg), st, 25)["foot_slip_mm"]
    assert slip["legacy"] > 5.0 and slip["calibrated"] < min(2.0, slip["legacy"] / 4)


def test_bad_contact_settings_name_the_field():
    with pytest.raises(ValueError, match="^contact"):
        humanoid_config("crawl", "paper", contact="soft")
    with pytest.raises(ValueError, match="^friction"):
        humanoid_config("crawl", "paper", contact="calibrated", friction=5.0)


def test_calibrated_all_pairs_are_explicit_and_the_same_contacts():
    """self_collision='all' under the calibrated contacts: the 136 self pairs and 18 floor pairs
    as an explicit list (per-pair friction solref), the same pairs MuJoCo's filter collides."""
    pairs = hm.all_pairs()
    assert len(pairs) == 136 and len(set(pairs)) == 136
    m_all = hm.load_model(humanoid_config("crawl", "paper", self_collision="all",
                                          contact="legacy"))
    m_cal = hm.load_model(humanoid_config("crawl", "paper", self_collision="all",
                                          contact="calibrated"))
    assert m_all.npair == 0 and m_cal.npair == 154
    # the dynamic filter's candidate pairs (MJX's slot list) are exactly these geom pairs
    names = lambda m, g: mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)  # noqa: E731
    from mujoco import mjx
    slots = hx.contact_slot_geoms(mjx.put_model(m_all, impl="jax"))
    dyn = {tuple(sorted((names(m_all, a), names(m_all, b)))) for a, b in slots}
    exp = {tuple(sorted((names(m_cal, a), names(m_cal, b))))
           for a, b in zip(m_cal.pair_geom1, m_cal.pair_geom2)}
    assert dyn == exp
