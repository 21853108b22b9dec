"""The task and action-set registries (dcob_jax/tasks.py, dcob_jax/action_set_families.py):
every registered family parses and builds, a family or task registered here is seen wherever
names are read, bad names are one line before anything is built, and the experiments built
through the registries carry the metadata and fingerprint recorded before them."""

import dataclasses
import json
import math
import pathlib
import sys
import warnings

import pytest

from dcob_jax import action_sets as asets
from dcob_jax import experiments
from dcob_jax.action_set_families import (ACTION_SET_FAMILIES, ActionSetFamily,
                                          action_set_specs, register_action_set_family)
from dcob_jax.presets import humanoid_config, nav_config
from dcob_jax.tasks import TASKS, register_task, task_config, task_names, task_of

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from metadata_cases import CASES  # noqa: E402

GRID = "'DCOB' or 'GRID<n>' with odd 3 <= n <= 9 (e.g. GRID3, GRID5)"
RADIAL = "'DCOB' or 'R<n>' with 1 <= n <= 4096 (e.g. R3, R16)"


@pytest.mark.parametrize("task, preset, name, spec", [
    ("nav", "paper", "DCOB", asets.DCOBSet((0.3,))),
    ("nav", "paper", "r16", asets.RadialSet(16, 10, 0.03)),
    ("nav", "skyai", " R3 ", asets.RadialSet(3, 11, 0.03)),
    ("nav", "paper", "R4096", asets.RadialSet(4096, 10, 0.03)),
    ("crawl", "paper", "dcob", asets.DCOBSet((0.075, 0.1, 0.2))),
    ("crawl", "paper", "GRID5", asets.GridSet(5, math.pi / 12, 20, "fixed", "hold_zero")),
    ("jump", "skyai", "grid3", asets.GridSet(3, math.pi / 12, 20, "per_tick", "free")),
    ("jump", "paper", "GRID9", asets.GridSet(9, math.pi / 12, 20, "fixed", "hold_zero")),
])
def test_each_family_parses_and_builds(task, preset, name, spec):
    cfg = task_config(task, preset)
    assert TASKS[task].action_sets([name], cfg) == [spec]
    assert spec.name == name.strip().upper()


def test_every_registered_task_builds_its_configs_and_default_sets():
    assert task_names() == ("nav", "crawl", "jump")
    assert task_names("humanoid") == ("crawl", "jump")
    for entry in TASKS.values():
        for preset in ("paper", "skyai"):
            cfg = entry.config(preset)
            assert isinstance(cfg, entry.config_class) and cfg.preset == preset
            assert task_of(cfg) is entry
            specs = entry.action_sets(entry.default_action_sets, cfg)
            assert [s.name for s in specs] == list(entry.default_action_sets)
    assert nav_config("skyai", gamma=0.5) == task_config("nav", "skyai", gamma=0.5)
    assert humanoid_config("jump", "skyai", substeps=10) == task_config("jump", "skyai", substeps=10)
    # the front doors' constants are the registry's
    assert experiments.FIG4_ACTION_SETS == ("DCOB", "R3", "R4", "R6", "R8", "R16", "R32", "R64")
    assert experiments.HUMANOID_ACTION_SETS == ("DCOB", "GRID3", "GRID5")
    assert [TASKS[t].default_episodes for t in task_names()] == [1000, 2000, 5000]


def test_preset_values_come_from_the_entries():
    # known values of the preset tables (paper §V, §VI; the SkyAI originals)
    assert nav_config("paper").learner.gamma == 0.99 and nav_config("skyai").radial_steps == 11
    assert humanoid_config("jump", "paper").learner.tau0 == 15.0
    assert humanoid_config("crawl", "skyai").learner.alpha_min == 0.05
    assert humanoid_config("crawl").contact == "calibrated" and humanoid_config("crawl").task == "crawl"
    with pytest.raises(ValueError, match="^task: not a humanoid setting"):
        TASKS["crawl"].config(task="jump")
    with pytest.raises(ValueError, match="^radial_stepz: not a navigation setting"):
        nav_config(radial_stepz=3)


@dataclasses.dataclass(frozen=True)
class SlowRadial(asets.RadialSet):
    """A test family: the radial directions held twice as long."""

    @property
    def name(self) -> str:
        return f"S{self.n_dir}"


@pytest.fixture
def slow_family(monkeypatch):
    monkeypatch.setattr("dcob_jax.action_set_families.ACTION_SET_FAMILIES",
                        dict(ACTION_SET_FAMILIES))
    monkeypatch.setattr("dcob_jax.tasks.TASKS", dict(TASKS))
    family = register_action_set_family(ActionSetFamily(
        "slow_radial", "S", "'S<n>' with 1 <= n <= 8", lambda n: 1 <= n <= 8,
        lambda n, cfg: SlowRadial(n, 2 * cfg.radial_steps, cfg.radial_u_max)))
    nav = TASKS["nav"]
    entry = register_task(dataclasses.replace(
        nav, name="slow_nav", action_set_families=nav.action_set_families + ("slow_radial",)))
    return family, entry


def test_a_new_family_and_task_appear_wherever_names_are_read(slow_family):
    from dcob_jax import tasks

    family, entry = slow_family
    assert "slow_nav" in tasks.task_names("navigation")
    cfg = tasks.task_config("slow_nav", "skyai")
    assert cfg == nav_config("skyai")
    assert tasks.task_of(cfg).name == "nav"  # the first task owning a NavConfig
    exp = experiments.task_experiment("slow_nav", action_sets="DCOB,s4", seeds=1, episodes=1)
    assert exp.metadata["action_sets"] == ["DCOB", "S4"] and exp.bundle.num_actions == (64, 4)
    assert exp.bundle.max_steps >= 20 and exp.metadata["task"] == "navigation"
    with pytest.raises(ValueError, match=r"allowed are 'DCOB' or 'R<n>' .* or 'S<n>' with 1 <= n <= 8$"):
        experiments.task_experiment("slow_nav", action_sets=["S9"])
    with pytest.raises(ValueError, match="unknown action set 'S4'"):  # not a family of 'nav'
        experiments.nav_experiment("paper", action_sets=["S4"])
    with pytest.raises(ValueError, match="action_set_family: 'slow_radial' is registered already"):
        register_action_set_family(family)
    with pytest.raises(ValueError, match="task: 'slow_nav' is registered already"):
        tasks.register_task(entry)
    with pytest.raises(ValueError, match="action_set_families: unknown family 'hexagonal'"):
        tasks.register_task(dataclasses.replace(entry, name="hex", action_set_families=("hexagonal",)))


@pytest.fixture
def nothing_built(monkeypatch):
    def fail(*a, **k):
        pytest.fail("reached the build")
    for fn in ("load_basis", "make_experiment", "nearest_bf_distances"):
        monkeypatch.setattr(experiments, fn, fail)
    for name in TASKS:
        monkeypatch.setitem(TASKS, name, dataclasses.replace(TASKS[name], make_task=fail))


@pytest.mark.parametrize("build, message", [
    (lambda: experiments.task_experiment("walk"),
     "task: got 'walk'; allowed values are 'nav', 'crawl', 'jump'"),
    (lambda: experiments.humanoid_experiment("walk"),
     "task: got 'walk'; allowed values are 'crawl', 'jump'"),
    (lambda: humanoid_config("nav"), "task: got 'nav'; allowed values are 'crawl', 'jump'"),
    (lambda: experiments.humanoid_experiment("crawl", action_sets=["DCOB", "R3"]),
     f"action_sets: unknown action set 'R3'; allowed are {GRID}"),
    (lambda: experiments.task_experiment("jump", action_sets="grid5,GRID4"),
     f"action_sets: unknown action set 'GRID4'; allowed are {GRID}"),
    (lambda: experiments.nav_experiment("skyai", action_sets=["R5x"]),
     f"action_sets: unknown action set 'R5X'; allowed are {RADIAL}"),
    (lambda: experiments.task_experiment("nav", action_sets=["GRID3"]),
     f"action_sets: unknown action set 'GRID3'; allowed are {RADIAL}"),
    (lambda: experiments.task_experiment("nav", action_sets=[]),
     "action_sets: empty; give at least one action set"),
    (lambda: experiments.task_experiment("nav", backend="native"),
     "backend: not an option of the 'nav' task; its options are none"),
    (lambda: experiments.task_experiment("crawl", engine="warp"),
     "engine: not an option of the 'crawl' task; its options are phys, backend, threads"),
    (lambda: experiments.task_experiment("crawl", decisions="fast"), "decisions: got 'fast'"),
    (lambda: experiments.nav_experiment(humanoid_config("jump")),
     "cfg: got the configuration of the 'jump' task; expected one of a navigation task"),
    (lambda: experiments.humanoid_experiment(nav_config()),
     "cfg: got the configuration of the 'nav' task; expected one of a humanoid task"),
    (lambda: experiments.task_experiment(object()), "cfg: got a object of no registered task"),
    (lambda: action_set_specs(["DCOB"], nav_config(), families=("dcob", "hex")),
     "action_set_families: unknown family 'hex'; registered are 'dcob', 'radial', 'grid'"),
])
def test_bad_names_are_one_line_before_anything_is_built(build, message, nothing_built):
    with pytest.raises(ValueError) as e:
        build()
    assert str(e.value).startswith(message) and "\n" not in str(e.value), str(e.value)


def _recorded():
    with open(ROOT / "tests" / "data" / "experiment_metadata.json") as f:
        return json.load(f)


def _metadata(exp):
    from dcob_jax.results.io import json_default
    from dcob_jax.runner.checkpoint import fingerprint

    return json.dumps(exp.metadata, default=json_default), fingerprint(exp, 100)


@pytest.mark.parametrize("name", list(CASES))
def test_metadata_and_fingerprint_as_recorded_before_the_registries(name, monkeypatch):
    if name.startswith(("crawl", "jump")):
        pytest.importorskip("mujoco")
    monkeypatch.chdir(ROOT)  # the shipped basis set's recorded path is relative to the checkout
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # steps_per_slot= in one case
        meta, fp = _metadata(CASES[name]())
    ref = _recorded()[name]
    assert meta == json.dumps(ref["metadata"])  # the same keys, in the same order, same values
    assert fp == ref["fingerprint"]


def test_steps_per_slot_is_a_deprecated_alias_of_steps_per_tick(monkeypatch):
    pytest.importorskip("mujoco")
    from e1_cases import _small_humanoid_basis

    kw = dict(preset="skyai", action_sets=["GRID5"], seeds=1, episodes=4,
              bf=_small_humanoid_basis(), decisions="batched")
    new = experiments.humanoid_experiment("crawl", steps_per_tick=2, **kw)
    with pytest.warns(DeprecationWarning, match="steps_per_slot is deprecated; use steps_per_tick"):
        old = experiments.humanoid_experiment("crawl", steps_per_slot=2, **kw)
    assert _metadata(new) == _metadata(old)
    assert _metadata(new)[1] == _recorded()["crawl_mjx_two_steps"]["fingerprint"]
    with pytest.raises(ValueError, match="steps_per_slot: the old name of steps_per_tick"):
        experiments.humanoid_experiment("crawl", steps_per_tick=2, steps_per_slot=2, **kw)


def _imports(path):
    import ast

    tree = ast.parse(path.read_text())
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            found |= {node.module} | {f"{node.module}.{a.name}" for a in node.names}
        elif isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
    return found


@pytest.mark.parametrize("module, above", [
    ("humanoid/replay.py", ("dcob_jax.experiments", "dcob_jax.tasks", "dcob_jax.presets")),
    ("tasks.py", ("dcob_jax.experiments", "dcob_jax.presets", "dcob_jax.runner")),
    ("action_set_families.py", ("dcob_jax.experiments", "dcob_jax.tasks", "dcob_jax.presets",
                                "dcob_jax.navigation", "dcob_jax.humanoid")),
])
def test_the_registries_import_nothing_above_them(module, above):
    found = _imports(ROOT / "dcob_jax" / module)
    assert not [m for m in found if m.startswith(above)], found
