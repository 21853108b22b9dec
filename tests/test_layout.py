"""Names that explain themselves (issue 10 item 4): the benchmarks import the ordinary way, as the
``benchmarks`` package run from the repository root, and the GPU jobs are one script whose
sub-commands say what they do."""

import os
import pathlib
import re
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
BENCHMARKS = sorted(p.stem for p in (ROOT / "benchmarks").glob("*.py") if p.stem != "__init__")


def test_no_benchmark_edits_sys_path():
    for name in BENCHMARKS:
        text = (ROOT / "benchmarks" / f"{name}.py").read_text()
        assert not re.search(r"sys\.path\.(insert|append)|sys\.path\s*\+?=", text), name


def test_no_script_edits_sys_path():
    # the scripts run against the installed package (pip install -e .), like the commands
    for path in sorted((ROOT / "scripts").glob("*.py")):
        assert not re.search(r"sys\.path\.(insert|append)|sys\.path\s*\+?=", path.read_text()), path.name


def test_no_code_under_docs():
    # docs/ holds results and their pages; the code that made them lives in scripts/ or benchmarks/
    assert sorted(str(p.relative_to(ROOT)) for p in (ROOT / "docs").rglob("*.py")) == []


def test_benchmarks_import_each_other_through_the_package():
    # a bare `from humanoid_throughput import …` works only with benchmarks/ on sys.path, and a
    # lazy one inside a sub-command is not reached by the --help run below (it cut a GPU call)
    bare = re.compile(r"^\s*(from|import)\s+(" + "|".join(BENCHMARKS) + r")\b", re.M)
    for name in BENCHMARKS:
        found = bare.findall((ROOT / "benchmarks" / f"{name}.py").read_text())
        assert not found, (name, found)


@pytest.mark.parametrize("name", [n for n in BENCHMARKS if n != "common"])
def test_benchmark_runs_as_a_module_of_the_package(name):
    if name == "humanoid_native":
        pytest.importorskip("mujoco")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}  # nothing but the checkout
    p = subprocess.run([sys.executable, "-m", f"benchmarks.{name}", "--help"], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "usage:" in p.stdout


def test_gpu_jobs_are_one_script_with_named_sub_commands():
    scripts = sorted(p.name for p in (ROOT / "scripts").glob("gpu*.sh"))
    assert scripts == ["gpu.sh"], scripts  # not gpu_call1.sh … named after when they ran
    p = subprocess.run(["bash", str(ROOT / "scripts" / "gpu.sh")], capture_output=True, text=True,
                       timeout=30)
    assert p.returncode == 2 and all(f"gpu.sh {job}" in p.stdout
                                     for job in ("bf", "short-runs", "throughput", "owed"))
    text = (ROOT / "scripts" / "gpu.sh").read_text()
    for module in re.findall(r"python3 -m (benchmarks\.\w+)", text):
        assert (ROOT / (module.replace(".", "/") + ".py")).exists(), module
    for script in re.findall(r"python3 (scripts/\w+\.py)", text):
        assert (ROOT / script).exists(), script


# ----- the house rules of the library (issue 25) ------------------------------------------------

import ast  # noqa: E402

LIBRARY = sorted((ROOT / "dcob_jax").rglob("*.py"))


def _tree(path):
    return ast.parse(path.read_text(encoding="utf-8"), str(path))


def _imports(tree):
    """(module, name) of every ``from dcob_jax… import name`` and (module, None) of every
    ``import dcob_jax…``, function-local ones included."""
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("dcob_jax"):
            for a in node.names:
                yield node.module, a.name
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("dcob_jax"):
                    yield a.name, None


def test_nothing_below_the_commands_imports_them():
    """The commands (dcob_jax/apps) are the top floor: no library module imports them."""
    up = [f"{p.relative_to(ROOT)}: {m}" for p in LIBRARY if "apps" not in p.parts
          for m, _ in _imports(_tree(p)) if m == "dcob_jax.apps" or m.startswith("dcob_jax.apps.")]
    assert not up, f"imports that run back up into dcob_jax.apps: {up}"


def test_no_private_name_crosses_a_module():
    """A name another module needs is public: no ``from dcob_jax.x import _name``."""
    private = [f"{p.relative_to(ROOT)}: {m}.{n}" for p in LIBRARY for m, n in _imports(_tree(p))
               if n and n.startswith("_") and not n.startswith("__")]
    assert not private, f"underscore names imported across modules: {private}"


def test_no_module_over_400_lines_and_no_function_over_80():
    long_modules = [f"{p.relative_to(ROOT)} ({n})" for p in LIBRARY
                    if (n := p.read_text(encoding="utf-8").count("\n")) > 400]
    long_functions = [f"{p.relative_to(ROOT)}:{f.name} ({f.end_lineno - f.lineno + 1})"
                      for p in LIBRARY for f in ast.walk(_tree(p))
                      if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef))
                      and f.end_lineno - f.lineno + 1 > 80]
    assert not long_modules and not long_functions, (long_modules, long_functions)
