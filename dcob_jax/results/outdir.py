"""The one rule for a run's output folder: results a user has are never replaced unasked.

A run of ``name`` into ``out_dir`` finds there, of an earlier run of that name, either

* nothing: it starts;
* a checkpoint (``<name>.ckpt.npz``): it continues that run (the checkpoint refuses other
  settings, naming them: :mod:`dcob_jax.runner.checkpoint`);
* the results of a *finished* run of the same settings (``<name>.json`` says ``complete`` and its
  settings are these), with or without a checkpoint: nothing is run and no file of it is
  rewritten; the saved result is returned, and a command draws only the plot, summary and figure
  files that are missing (:func:`missing`);
* anything else of that name (an unfinished run without its checkpoint, a finished run of other
  settings, results without their metadata, a plot of an earlier run): the run stops before any
  work with one line naming the files, and how to go on: another output folder, or ``--no-resume``
  / ``resume=False``, which is the way to ask for them to be replaced.

Every command (``dcob-nav``, ``dcob-humanoid`` and its parts, ``dcob-ngnet-em``, ``dcob-replay``)
and the library's :func:`dcob_jax.runner.run` go through :func:`claim` (or, for outputs that are not
a run's, :func:`refuse_existing`). This module imports nothing heavy: the commands call it before
they build anything.
"""

from __future__ import annotations

import json
import os

from dcob_jax.checks import renamed_keyword

# what runner.run writes (the data of a run) and what the commands draw from it
DATA_SUFFIXES = (".npz", ".json", "_theta.npz", ".ckpt.npz")
DRAWN_SUFFIXES = (".png", "_summary.md", "_summary.json", "_figure.png", "_figure.md",
                  "_figure.json")
# metadata that changes no number (the native backend's thread count; see checkpoint.fingerprint)
NOT_SETTINGS = ("threads",)

FRESH, CONTINUE, FINISHED = "fresh", "continue", "finished"


class OutDirRefused(ValueError):
    """The output folder holds results this run would replace. ``str()`` is the library's line;
    :meth:`line` the same for a command (its flags)."""

    def __init__(self, out_dir: str, files: list[str], why: str):
        self.out_dir, self.files, self.why = out_dir, list(files), why
        super().__init__(self.line())

    def line(self, out_flag: str = "out_dir", replace_flag: str = "resume=False") -> str:
        shown = ", ".join(self.files[:6]) + (f" and {len(self.files) - 6} more" if len(self.files) > 6 else "")
        return (f"{out_flag}: {self.out_dir} holds {self.why} ({shown}), which this run would "
                f"replace; give another {out_flag}, or {replace_flag} to replace them")


class OtherSettings(OutDirRefused):
    """The folder's checkpoint is a run of other settings (listed: name, there, now)."""

    def __init__(self, out_dir: str, name: str, diffs):
        self.ckpt, self.diffs = os.path.join(out_dir, name + ".ckpt.npz"), list(diffs)
        super().__init__(out_dir, [name + ".ckpt.npz"], "")

    def line(self, out_flag: str = "out_dir", replace_flag: str = "resume=False") -> str:
        how = ("remove it, or start over: --no-resume (command line), resume=False (runner.run)"
               if out_flag == "out_dir" else f"give another {out_flag}, or {replace_flag} to start over")
        return (f"resume: {self.ckpt} belongs to another run (settings differ: "
                f"{describe(self.diffs)}); {how}")


def present(out_dir: str, name: str, suffixes=DATA_SUFFIXES + DRAWN_SUFFIXES) -> list[str]:
    """The files of run ``name`` in ``out_dir`` (file names), in ``suffixes`` order."""
    return [name + s for s in suffixes if os.path.isfile(os.path.join(out_dir, name + s))]


def missing(out_dir: str, name: str, suffix: str) -> bool:
    """Whether ``<name><suffix>`` is absent (a command draws it, after a finished run, only then)."""
    return not os.path.exists(os.path.join(out_dir, name + suffix))


def _plain(obj):
    """A JSON round trip: what ``obj`` reads as once saved (tuples lists, NumPy numbers Python's)."""
    from dcob_jax.results.io import json_default

    return json.loads(json.dumps(obj, default=json_default, sort_keys=True))


def settings(metadata: dict) -> dict:
    """The settings a run's numbers depend on: its metadata less what changes none."""
    from dcob_jax.results.io import semantic_metadata

    meta = _plain(metadata)
    # 'batched' decisions were the only form before the key existed (as checkpoint.fingerprint)
    if isinstance(meta, dict) and meta.get("decisions") == "batched":
        meta = {k: v for k, v in meta.items() if k != "decisions"}
    return semantic_metadata(meta, NOT_SETTINGS)


def differences(there, now, path: str = "") -> list[tuple[str, object, object]]:
    """Every setting (dotted name) whose value differs: [(name, value there, value now)]; a
    setting one side lacks shows as ``None`` (written as 'absent')."""
    if isinstance(there, dict) and isinstance(now, dict):
        out = []
        for k in sorted(set(there) | set(now)):
            sub = f"{path}.{k}" if path else str(k)
            if k not in there or k not in now:
                out.append((sub, there.get(k, _ABSENT), now.get(k, _ABSENT)))
            else:
                out.extend(differences(there[k], now[k], sub))
        return out
    return [] if there == now else [(path or "settings", there, now)]


class _Absent:
    def __repr__(self):
        return "absent"


_ABSENT = _Absent()


def describe(diffs, limit: int = 4) -> str:
    """``episodes 1000 there, 10 now; seeds [0, 1] there, [0] now`` (the first ``limit``)."""
    def short(v):
        s = "absent" if v is _ABSENT else json.dumps(v) if not isinstance(v, str) else v
        return s if len(s) <= 40 else s[:37] + "…"

    parts = [f"{n} {short(a)} there, {short(b)} now" for n, a, b in diffs[:limit]]
    if len(diffs) > limit:
        parts.append(f"and {len(diffs) - limit} more")
    return "; ".join(parts)


def read_json(path: str):
    try:
        with open(path) as f:
            d = json.load(f)
        return d if isinstance(d, dict) else None
    except (OSError, ValueError):
        return None


def claim(out_dir: str, name: str, *, resume: bool, metadata: dict,
          ticks_per_chunk: int | None = None, need: tuple[str, ...] = (),
          slots_per_chunk: int | None = None) -> str:
    """What a run of ``name`` with these settings may do in ``out_dir``: :data:`FRESH`,
    :data:`CONTINUE` (its checkpoint is there) or :data:`FINISHED` (a finished run of these
    settings is there: run nothing, rewrite nothing); :class:`OutDirRefused` otherwise.
    ``resume=False`` is the user asking to replace what is there (FRESH). ``need``: data
    suffixes the caller would write at the end (``'_theta.npz'``); a finished run lacking one is
    continued from its checkpoint if it has one (which rewrites its data), else refused.
    ``slots_per_chunk``: the deprecated name of ``ticks_per_chunk``."""
    ticks = renamed_keyword("ticks_per_chunk", ticks_per_chunk, "slots_per_chunk", slots_per_chunk)
    files = present(out_dir, name)
    if not files or not resume:
        return FRESH
    has_ckpt = name + ".ckpt.npz" in files
    meta = read_json(os.path.join(out_dir, name + ".json"))
    if meta is not None and meta.get("complete") and isinstance(meta.get("metadata"), dict) \
            and name + ".npz" in files:
        diffs = differences(settings(meta["metadata"]), settings(metadata)) + _tick_diff(meta, ticks)
        if diffs and has_ckpt:
            raise OtherSettings(out_dir, name, diffs)
        if diffs:
            raise OutDirRefused(out_dir, files, f"the results of a finished run of other settings "
                                f"({describe(diffs)})")
        lacking = [s for s in need if name + s not in files]
        if not lacking:
            return FINISHED
        if has_ckpt:
            return CONTINUE
        raise OutDirRefused(out_dir, files, f"the results of a finished run without its "
                            f"{', '.join(name + s for s in lacking)} or a checkpoint to redraw it from")
    if has_ckpt:
        # its settings are those of the run's metadata, written with every checkpoint: a
        # checkpoint of other settings is refused here, naming them, before anything is built
        if meta is not None and isinstance(meta.get("metadata"), dict):
            diffs = differences(settings(meta["metadata"]), settings(metadata)) + _tick_diff(meta, ticks)
            if diffs:
                raise OtherSettings(out_dir, name, diffs)
        return CONTINUE
    if meta is None:
        why = (f"files of a run of {name} without its metadata {name}.json" if name + ".json" not in files
               else f"results whose metadata {name}.json is unreadable")
    elif not meta.get("complete"):
        why = "the results of an unfinished run without its checkpoint (it cannot be continued)"
    else:
        why = f"the metadata of a finished run without its {name}.npz"
    raise OutDirRefused(out_dir, files, why)


def _tick_diff(meta: dict, ticks_per_chunk: int | None) -> list:
    # "slots_per_chunk": the results file format's name of the key (older files load unchanged)
    there = meta.get("slots_per_chunk")
    if ticks_per_chunk is None or there in (None, ticks_per_chunk):
        return []
    return [("ticks_per_chunk", there, ticks_per_chunk)]


def refuse_existing(out_dir: str, files: list[str], why: str = "files of an earlier run") -> None:
    """:class:`OutDirRefused` if any of ``files`` (names in ``out_dir``) exists: for outputs that
    are not a run's (a replay, a basis set) and are not to be replaced unasked."""
    there = [f for f in files if os.path.lexists(os.path.join(out_dir, f))]
    if there:
        raise OutDirRefused(out_dir, there, why)


def load_finished(out_dir: str, name: str):
    """The finished run's saved result (a :class:`~dcob_jax.results.io.RunResult`), its ``info``
    marking that this call ran nothing: ``reused`` True, ``chunks_this_call`` and ``run_s`` 0."""
    from dcob_jax.results.io import load_result

    res = load_result(os.path.join(out_dir, name + ".npz"))
    info = dict(res.info, reused=True, chunks_this_call=0, run_s=0.0,
                compile_s=0.0)
    return res._replace(info=info)
