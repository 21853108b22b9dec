"""A learner's episodes in the order they started.

A run logs each learner's episodes in the order they complete (``RunResult``; the episode slot
that ran each one in ``ep_slot``). With one episode in flight (E = 1, the paper's algorithm) that
is the order they ran. With E > 1 it is not the order of the learner's experience: a long episode
(a failed crawl that runs to the time limit) completes after short ones that started later, so
in completion order the last window of a run over-weights long, failed episodes started earlier
under an older policy. Read as a learning curve, episode i should be the i-th episode the
learner *started*: the policy of that moment.

The start order follows from the log alone. Every slot starts an episode at t = 0 (at most N of
them, the learner's budget), and a slot that completes an episode starts its next one on the same
tick while the learner has started fewer than N. So the k-th episode of a slot started when the
slot's (k−1)-th completed: its place in the start order is that episode's place in the
completion order (ties at t = 0 broken by slot, as the program starts them). Episodes still in
flight in a partial run take their places too; only the complete prefix of the start order is
kept (:func:`in_start_order`), so a window never mixes in episodes that started after one that
has not yet ended.
"""

from __future__ import annotations

import numpy as np

from dcob_jax.results.io import RunResult


def start_order(slots, budget: int, in_flight: int) -> tuple[np.ndarray, int]:
    """One learner: ``slots`` (c,) the slot of each completed episode in completion order.
    Returns (perm (p,), p): ``perm[i]`` is the completion index of the i-th started episode, for
    the p started episodes before the first one still in flight (all c when none is)."""
    slots = np.asarray(slots, np.int64)
    first = min(int(in_flight), int(budget))
    running = {s: (-1, s) for s in range(first)}  # slot -> start key of its current episode
    started = first
    keys, done = [], {}  # start key of every started episode; key -> completion index
    keys.extend(running.values())
    for j, s in enumerate(slots.tolist()):
        if s not in running:
            raise ValueError(f"ep_slot: completion {j} is in slot {s}, which runs no episode "
                             f"then (E = {in_flight}, N = {budget})")
        done[running.pop(s)] = j
        if started < budget:
            running[s] = (j, s)
            keys.append((j, s))
            started += 1
    perm = []
    for key in sorted(keys):
        if key not in done:
            break  # still in flight: the complete prefix ends here
        perm.append(done[key])
    return np.asarray(perm, np.int64), len(perm)


def in_start_order(result: RunResult, in_flight: int | None = None) -> RunResult:
    """``result`` with each learner's episodes in start order; ``completed`` is the complete
    prefix of that order (entries past it: NaN returns, −1 elsewhere). ``in_flight``: E (default:
    the run's metadata, else one more than the largest slot logged). With E = 1, or without
    ``ep_slot``, the result itself."""
    if result.ep_slot is None or (result.info or {}).get("episode_order") == "start":
        return result
    slot = np.asarray(result.ep_slot)
    if in_flight is None:
        meta = (result.info or {}).get("metadata") or {}
        in_flight = int(meta.get("episodes_in_flight") or (int(slot.max(initial=0)) + 1))
    if in_flight <= 1:
        return result
    budget = slot.shape[1]
    arrays = {k: np.array(getattr(result, k)) for k in ("returns", "ep_len", "ep_actions",
                                                        "ep_end", "ep_slot")}
    out = {k: np.full_like(a, np.nan if k == "returns" else -1) for k, a in arrays.items()}
    completed = np.array(result.completed)
    for w in range(slot.shape[0]):
        c = int(result.completed[w])
        perm, p = start_order(slot[w, :c], budget, in_flight)
        for k, a in arrays.items():
            out[k][w, :p] = a[w, perm]
        completed[w] = p
    info = dict(result.info or {}, episode_order="start")
    return result._replace(completed=completed, info=info, **out)
