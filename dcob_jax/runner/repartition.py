"""Start a run from the checkpoints of other runs of the same experiment that hold its learners:
re-partitioning a figure's seed parts (e.g. five two-seed processes joined into two five-seed
ones, or one part split over two machines).

A learner's numbers do not depend on the batch it runs in (a gathered learner shares nothing
with its neighbours; a learner's key depends on its seed only), and every part advances each of
its learners by the same ticks per chunk. So parts stopped after the same number of chunks hold
exactly the learners a run of their union would hold after that many chunks, and a run started
from them continues exactly (a test compares it with the uninterrupted joint run, bit for bit).
"""

from __future__ import annotations

import json

import jax
import numpy as np

from dcob_jax.results.io import json_default
from dcob_jax.results.merge import comparable_metadata, first_difference
from dcob_jax.runner.checkpoint import OtherRunsCheckpoint, fingerprint, load_checkpoint
from dcob_jax.runner.experiment import Experiment


def _labels(exp: Experiment) -> list[tuple]:
    w = exp.learners
    return [(w.set_names[s], tuple(float(v) for v in w.hypers[h]), int(sd))
            for s, h, sd in zip(w.set_index, w.hyper_index, w.seed)]


def _describe(label) -> str:
    return f"{label[0]} seed {label[2]}"


def _settings(exp: Experiment) -> dict:
    # through JSON, as a result file holds it (arrays and dataclasses become lists and strings),
    # then compared as the merge of a figure's parts compares them
    return comparable_metadata(json.loads(json.dumps(exp.metadata, default=json_default)))


def state_from_parts(exp: Experiment, parts, ticks_per_chunk: int) -> dict:
    """The full state of ``exp``'s learners taken from other runs' checkpoints.

    ``parts``: ``[(checkpoint path, that run's Experiment), …]``; each experiment must equal
    ``exp`` in every setting but its seeds (the fingerprint of its checkpoint is checked against
    it, with this run's ``ticks_per_chunk``). Every learner of ``exp`` must be in exactly one
    part; a part's other learners are left out. All parts must be at the same chunk.

    Returns dict(state (NumPy pytree, learner-indexed like the runner's host state), chunks,
    run_s (what these learners have cost so far: each part's running time in process-seconds,
    shared out equally over its learners, summed over the learners taken), joined_from (one
    entry per part used: path, fingerprint, chunks, run_s, seeds, learners, learners_taken)).
    """
    if not parts:
        raise ValueError("init_from: no parts given")
    want = _labels(exp)
    found: dict[tuple, tuple[int, int]] = {}  # label -> (part, row)
    loaded, joined = [], []
    for p, (path, pexp) in enumerate(parts):
        state, entry = _load_part(exp, path, pexp, ticks_per_chunk)
        loaded.append(state)
        joined.append(entry)
        for row, label in enumerate(_labels(pexp)):
            if label in found and label in want:
                raise ValueError(f"init_from: {_describe(label)} is in both "
                                 f"{parts[found[label][0]][0]} and {path}")
            found.setdefault(label, (p, row))
    missing = [_describe(lb) for lb in want if lb not in found]
    if missing:
        raise ValueError(f"init_from: {', '.join(missing)} in none of the parts")
    used = sorted({found[lb][0] for lb in want})
    joined = [joined[i] for i in used]
    chunks = _common_chunk(joined)
    rows = [found[lb] for lb in want]
    for i, j in zip(used, joined):  # a part's running time, shared out over its learners
        j["learners"], j["learners_taken"] = len(parts[i][1].learners.seed), sum(p == i for p, _ in rows)

    def take(*leaves):
        return np.stack([leaves[p][r] for p, r in rows])

    state = jax.tree.map(take, *loaded)
    run_s = sum(j["run_s"] * j["learners_taken"] / j["learners"] for j in joined)
    return dict(state=state, chunks=chunks, run_s=float(run_s), joined_from=joined)


def _load_part(exp: Experiment, path, pexp: Experiment, ticks_per_chunk: int):
    """One part's state (NumPy) and its ``joined_from`` entry; a ValueError naming the part if
    its settings or its checkpoint are not this run's."""
    diff = first_difference(_settings(exp), _settings(pexp))
    if diff:
        raise ValueError(f"init_from: {path}: {diff} differs from this run's; only the "
                         f"seeds may differ between the parts and the run")
    init = jax.vmap(pexp.program.init, in_axes=(0, 0, 0, None))
    template = jax.eval_shape(init, *pexp.device_inputs(), pexp.shared)
    fp = fingerprint(pexp, ticks_per_chunk)
    try:
        ck = load_checkpoint(path, template, fp)
    except OtherRunsCheckpoint:
        raise ValueError(f"init_from: {path} was not written by a run of these settings "
                         f"and seeds {pexp.metadata.get('seeds')} with "
                         f"{ticks_per_chunk} ticks per chunk") from None
    entry = dict(path=str(path), fingerprint=fp, chunks=ck["chunks"], run_s=ck["run_s"],
                 seeds=list(pexp.metadata.get("seeds", [])))
    if ck.get("joined_from"):
        entry["joined_from"] = ck["joined_from"]
    return jax.tree.map(np.asarray, ck["state"]), entry


def _common_chunk(joined: list) -> int:
    """The chunk all the parts used are at (a ValueError naming them if they differ)."""
    chunks = {j["chunks"] for j in joined}
    if len(chunks) > 1:
        at = ", ".join(f"{j['path']}: {j['chunks']}" for j in joined)
        raise ValueError(f"init_from: the parts are at different chunks ({at}); continue each to "
                         f"the same chunk first (dcob-humanoid --max-chunks N)")
    return chunks.pop()
