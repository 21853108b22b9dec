"""One figure from runs of disjoint learners: a figure's learners (action set × seed) may be split
over several processes or machines (``dcob-humanoid --seeds 0-4`` here, ``--seeds 5-9`` there)
and merged afterwards into the result one run of all of them would have written.

That is exact, not approximate, where a learner's numbers do not depend on the batch around it:
the native backend (each world is its own C simulation) with gathered decisions (each learner
decides alone on its own rows of θ; ``tests/test_native.py`` checks a learner alone against the
same learner in a batch, bit for bit). With batched decisions or MJX the merged figure is as
valid, but a learner's last bits may differ from those of one joint run.

:func:`merge_results` checks that the parts are runs of one experiment (the same task, settings,
basis set, action sets, episode budget and decision form: every metadata field but the seeds,
the learner count (``worlds``) and the CPU thread count, which changes no number) with no learner
twice, and orders the learners as :func:`dcob_jax.runner.make_learners` does (set, then setting,
then seed).
"""

from __future__ import annotations

import os
from typing import Sequence

import numpy as np

from dcob_jax.results.io import RunResult, semantic_metadata
from dcob_jax.results.learners import SavedLearners

# metadata fields that may differ between the parts of one experiment
PART_FIELDS = ("seeds", "worlds", "threads")


def comparable_metadata(meta: dict) -> dict:
    # the basis file's path may differ (parts run in different checkouts or machines): its
    # SHA-256 is compared instead
    return semantic_metadata({k: v for k, v in meta.items() if k not in PART_FIELDS})


def first_difference(a, b, path="metadata"):
    """The first path (``metadata.a.b[2]``) at which two JSON-like trees differ, or None."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                return f"{path}.{k}"
            d = first_difference(a[k], b[k], f"{path}.{k}")
            if d:
                return d
        return None
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        if len(a) != len(b):
            return path
        for i, (u, v) in enumerate(zip(a, b)):
            d = first_difference(u, v, f"{path}[{i}]")
            if d:
                return d
        return None
    return None if a == b else path


def _order(set_index, hyper_index, seed) -> np.ndarray:
    keys = np.stack([np.asarray(set_index), np.asarray(hyper_index), np.asarray(seed)])
    return np.lexsort(keys[::-1])  # set slowest, seed fastest


def merge_results(parts: Sequence[RunResult], names: Sequence[str] | None = None) -> RunResult:
    """The parts' learners as one result (see the module docstring). ``names`` label the parts
    in errors and in ``info['parts']`` (default part0, part1, …). A ValueError names the part and
    the field where the parts are not one experiment."""
    parts = list(parts)
    if not parts:
        raise ValueError("merge: no parts given")
    names = [f"part{i}" for i in range(len(parts))] if names is None else list(names)
    first = parts[0]
    meta0 = _check_parts(parts, names)
    cat = lambda f: np.concatenate([np.asarray(f(p)) for p in parts])  # noqa: E731
    set_index, hyper_index, seed = (cat(lambda p, k=k: p.labels[k])
                                    for k in ("set_index", "hyper_index", "seed"))
    _check_each_learner_once(parts, names, set_index, hyper_index, seed)
    order = _order(set_index, hyper_index, seed)
    slot = None if any(p.ep_slot is None for p in parts) else cat(lambda p: p.ep_slot)[order]
    labels = dict(set_index=set_index[order], hyper_index=hyper_index[order], seed=seed[order],
                  set_names=list(first.labels["set_names"]))
    meta = dict(meta0, seeds=sorted({int(s) for s in seed.tolist()}), worlds=int(seed.size))
    return RunResult(cat(lambda p: p.returns)[order], cat(lambda p: p.ep_len)[order],
                     cat(lambda p: p.ep_actions)[order], cat(lambda p: p.ep_end)[order],
                     cat(lambda p: p.completed)[order], cat(lambda p: p.diverged)[order],
                     cat(lambda p: p.diverged_at)[order], labels, _merged_info(parts, names, meta),
                     slot)


def _check_parts(parts: list, names: list) -> dict:
    """The first part's metadata; a ValueError naming the part and the field where the parts are
    not one experiment."""
    first = parts[0]
    meta0 = first.info.get("metadata")
    if meta0 is None:
        raise ValueError(f"merge: {names[0]} has no metadata (its .json beside the .npz is missing)")
    for name, p in zip(names[1:], parts[1:]):
        meta = p.info.get("metadata")
        if meta is None:
            raise ValueError(f"merge: {name} has no metadata (its .json beside the .npz is missing)")
        diff = first_difference(comparable_metadata(meta0), comparable_metadata(meta))
        if diff:
            raise ValueError(f"merge: {name} is not a part of the same experiment as {names[0]}: "
                             f"{diff} differs")
        if list(p.labels["set_names"]) != list(first.labels["set_names"]):
            raise ValueError(f"merge: {name} has action sets {p.labels['set_names']}, "
                             f"{names[0]} {first.labels['set_names']}")
        if p.returns.shape[1] != first.returns.shape[1]:
            raise ValueError(f"merge: {name} has {p.returns.shape[1]} episodes per learner, "
                             f"{names[0]} {first.returns.shape[1]}")
    return meta0


def _check_each_learner_once(parts: list, names: list, set_index, hyper_index, seed) -> None:
    """A ValueError naming the learner and the two parts that both hold it."""
    first = parts[0]
    owner = np.concatenate([np.full(p.returns.shape[0], i) for i, p in enumerate(parts)])
    seen: dict = {}
    for w, key in enumerate(zip(set_index.tolist(), hyper_index.tolist(), seed.tolist())):
        if key in seen:
            s = first.labels["set_names"][key[0]]
            raise ValueError(f"merge: learner {s} seed {key[2]} (setting {key[1]}) is in both "
                             f"{names[seen[key]]} and {names[owner[w]]}")
        seen[key] = owner[w]


def _merged_info(parts: list, names: list, meta: dict) -> dict:
    """The merged result's info: its metadata, each part's provenance and the wall times."""
    first = parts[0]
    part_info = [dict(name=n, worlds=int(p.returns.shape[0]),
                      seeds=sorted({int(s) for s in np.asarray(p.labels["seed"]).tolist()}),
                      run_s=p.info.get("total_run_s", p.info.get("run_s")),
                      compile_s=p.info.get("compile_s"), complete=p.info.get("complete"),
                      threads=p.info.get("metadata", {}).get("threads"),
                      environment=p.info.get("environment"), fingerprint=p.info.get("fingerprint"))
                 for n, p in zip(names, parts)]
    run_s = [pi["run_s"] for pi in part_info if pi["run_s"] is not None]
    info = dict(metadata=meta, environment=first.info.get("environment"), merged_from=part_info,
                complete=all(bool(p.info.get("complete")) for p in parts),
                # the parts ran side by side: the figure's wall time is the longest part's
                run_s=max(run_s) if run_s else None, total_run_s=max(run_s) if run_s else None,
                sum_run_s=sum(run_s) if run_s else None,
                compile_s=max((pi["compile_s"] or 0.0) for pi in part_info),
                # the results file format's names: 'slots_per_chunk' (ticks per chunk), 'worlds'
                slots_per_chunk=first.info.get("slots_per_chunk"))
    return info


def merge_learners(parts: Sequence[SavedLearners]) -> SavedLearners:
    """The saved θ of the parts as one file's contents, in :func:`merge_results`' order."""
    parts = list(parts)
    if not parts:
        raise ValueError("merge: no saved learners given")
    first = parts[0]
    for p in parts[1:]:
        for field in ("set_names", "task", "preset", "bf_sha256"):
            if getattr(p, field) != getattr(first, field):
                raise ValueError(f"merge: {p.path}: {field} {getattr(p, field)!r} differs from "
                                 f"{first.path}'s {getattr(first, field)!r}")
        if not np.array_equal(p.num_actions, first.num_actions) or p.theta.shape[1:] != first.theta.shape[1:]:
            raise ValueError(f"merge: {p.path}: θ of another shape than {first.path}'s")
    cat = lambda f: np.concatenate([np.asarray(f(p)) for p in parts])  # noqa: E731
    set_index, hyper_index, seed = cat(lambda p: p.set_index), cat(lambda p: p.hyper_index), cat(lambda p: p.seed)
    order = _order(set_index, hyper_index, seed)
    return first._replace(theta=cat(lambda p: p.theta)[order], set_index=set_index[order],
                          seed=seed[order], hyper_index=hyper_index[order],
                          n_eps=cat(lambda p: p.n_eps)[order], path="")


def merge_run_dirs(dirs: Sequence[str], task: str, out: str) -> tuple[RunResult, bool]:
    """Merge the runs in the folders ``dirs`` (each a run's ``--out``: ``<task>.npz`` with its
    ``.json``) into ``out``: ``<task>.npz`` / ``.json`` and, when every part has its learners
    (its final ``<task>_theta.npz`` or, a part still running, its checkpoint's), ``<task>_theta.npz``.
    Returns the merged result and whether the θ file was written. A ValueError names the part."""
    from dcob_jax.results.io import atomic_json, load_result, save_result
    from dcob_jax.results.learners import load_theta, save_theta

    results = []
    for d in dirs:
        path = os.path.join(d, task + ".npz")
        if not os.path.isfile(path):
            raise ValueError(f"{d}: no {task}.npz (is the task right?)")
        results.append(load_result(path))
    merged = merge_results(results, names=list(dirs))
    thetas = []
    for d in dirs:
        final, ckpt = (os.path.join(d, task + s) for s in ("_theta.npz", ".ckpt.npz"))
        thetas.append(final if os.path.isfile(final) else ckpt if os.path.isfile(ckpt) else None)
    learners = (merge_learners([load_theta(t) for t in thetas])
                if all(t is not None for t in thetas) else None)
    os.makedirs(out, exist_ok=True)
    base = os.path.join(out, task)
    save_result(base + ".npz", merged)
    atomic_json(base + ".json", dict(merged.info, completed_episodes=int(merged.completed.sum())))
    if learners is not None:
        save_theta(base + "_theta.npz", learners.theta, set_names=learners.set_names,
                   set_index=learners.set_index, seed=learners.seed,
                   num_actions=learners.num_actions, task=learners.task, preset=learners.preset,
                   bf_sha256=learners.bf_sha256, hyper_index=learners.hyper_index,
                   n_eps=learners.n_eps, config=learners.config)
    return merged, learners is not None
