"""Dependencies (issue 9 item 7): the tested JAX range with an upper bound below the next minor,
the test extra built on the mjx extra instead of repeating its pins, the MuJoCo pair pinned."""

import pathlib
import re
import tomllib

ROOT = pathlib.Path(__file__).resolve().parents[1]
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def _req(reqs, name):
    hits = [r for r in reqs if re.match(rf"{re.escape(name)}(\[|[<>=!~ ]|$)", r)]
    assert len(hits) == 1, (name, reqs)
    return hits[0]


def test_jax_has_a_tested_range_with_an_upper_bound_below_a_minor():
    for req in (_req(PROJECT["dependencies"], "jax"), _req(PROJECT["optional-dependencies"]["cuda"], "jax")):
        assert re.search(r">=\s*0\.10\.2", req), req
        upper = re.search(r"<\s*(\d+)\.(\d+)(?:\.0)?\s*(,|$)", req)
        assert upper, f"{req}: no upper bound"


def test_cuda_extra_names_the_jax_cuda_wheels():
    assert _req(PROJECT["optional-dependencies"]["cuda"], "jax").startswith("jax[cuda13]")


def test_test_extra_builds_on_the_mjx_extra():
    extras = PROJECT["optional-dependencies"]
    assert extras["mjx"] == ["mujoco==4.0.1", "mujoco-mjx==3.17.0"]
    assert "dcob_jax[mjx]" in extras["test"]
    assert not any(r.startswith("mujoco") for r in extras["test"]), "the mjx pins, repeated"


def test_readme_shows_each_install_and_says_why():
    readme = (ROOT / "README.md").read_text()
    for text in ("pip install -e .", "pip install -e '.[mjx]'", "pip install -e '.[cuda", "jax[cuda13]",
                 'python -c "import jax; print(jax.devices())"', "mujoco==4.0.1", "<0.12"):
        assert text in readme, text


def test_package_import_is_light_and_every_public_name_resolves():
    import subprocess
    import sys

    code = "import sys, dcob_jax; print(sorted(m for m in ('jax', 'mujoco', 'matplotlib') if m in sys.modules))"
    p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                       timeout=60, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert p.returncode == 0 and p.stdout.strip() == "[]", p.stdout + p.stderr
    import dcob_jax

    for name in dcob_jax.__all__:
        assert getattr(dcob_jax, name) is not None, name
    assert dcob_jax.runner.run is dcob_jax.run  # submodules as attributes, as before
