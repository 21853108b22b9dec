"""Scratch: which part of the calibrated contact setting costs on MJX (not committed)."""
import dataclasses, sys
import dcob_jax.humanoid.config as hc
import dcob_jax.humanoid.model as hm
from benchmarks import humanoid_throughput as ht
from dcob_jax.presets import humanoid_config, LONG_RUN

cal = hm.CONTACT_SETTINGS["calibrated"]
variants = {
    "cal_pyramidal": dict(cal, cone="pyramidal"),
    "cal_impratio1": dict(cal, impratio=1.0),
    "cal_mu_default": dict(cal, friction=None),
    "cal_no_solreffriction": dict(cal, solreffriction=None),
    "cal_no_pd_in_solve": dict(cal, pd_in_solve=False),
    "legacy_elliptic": dict(hm.CONTACT_SETTINGS["legacy"], cone="elliptic"),
}
hm.CONTACT_SETTINGS.update(variants)
hc.CONTACT_NAMES = tuple(hm.CONTACT_SETTINGS)
names = sys.argv[1].split(",")
batch = int(sys.argv[2]); lr = len(sys.argv) > 3
for n in names:
    cfg = humanoid_config("crawl", "paper", **(LONG_RUN if lr else {}), contact=n)
    ht.measure_bare(cfg, batch, 20, 3, "ablation_" + n, None)
