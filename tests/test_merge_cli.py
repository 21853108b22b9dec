"""``dcob-merge`` (dcob_jax.apps.merge): the command's conventions. The merge itself, bit for bit
against the joint run, is tests/test_native.py::test_split_seeds_merge_to_the_joint_run."""

import subprocess
import sys

import pytest

from dcob_jax.apps import merge as merge_app


def _err(capsys):
    return capsys.readouterr().err.strip().splitlines()


def test_help_is_fast_and_imports_nothing_heavy():
    code = ("import sys; from dcob_jax.apps.merge import main\n"
            "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
            "assert 'jax' not in sys.modules and 'numpy' not in sys.modules, sorted(sys.modules)")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    assert "usage: dcob-merge" in p.stdout and "--force" in p.stdout


@pytest.mark.parametrize("argv, needle", [
    (["--out", "OUT", "P0"], "the following arguments are required: --task"),
    (["--task", "a/b", "--out", "OUT", "P0"], "argument --task: got 'a/b'"),
    (["--task", "crawl", "--out", "OUT", "MISSING"], "PART_DIR 'MISSING': no such folder"),
])
def test_bad_input_is_one_line_exit_2(argv, needle, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "P0").mkdir()
    assert merge_app.main(argv) == 2
    err = _err(capsys)
    assert len(err) == 1 and err[0].startswith("dcob-merge: error: ") and needle in err[0], err


def test_out_that_is_a_part_is_refused(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "P0").mkdir()
    assert merge_app.main(["--task", "crawl", "--out", "P0/.", "P0"]) == 2
    assert "is also a PART_DIR" in _err(capsys)[0]


def test_results_in_out_are_not_replaced_unless_asked(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "P0").mkdir()
    (tmp_path / "OUT").mkdir()
    (tmp_path / "OUT" / "crawl.npz").write_bytes(b"a finished result")
    assert merge_app.main(["--task", "crawl", "--out", "OUT", "P0"]) == 2
    err = _err(capsys)
    assert len(err) == 1 and "already holds crawl.npz" in err[0] and "--force" in err[0]
    assert (tmp_path / "OUT" / "crawl.npz").read_bytes() == b"a finished result"
    # with --force the merge goes on (and here stops at the part that has no result, one line)
    assert merge_app.main(["--task", "crawl", "--out", "OUT", "--force", "P0"]) == 2
    assert "P0: no crawl.npz" in _err(capsys)[0]
    (tmp_path / "OUT" / "crawl.ckpt.npz").write_bytes(b"a run's checkpoint")
    assert merge_app.main(["--task", "crawl", "--out", "OUT", "--force", "P0"]) == 2
    assert "holds a run's checkpoint" in _err(capsys)[0]
