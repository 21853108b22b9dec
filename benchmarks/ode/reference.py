"""ctypes access to ``humanoid_ode.c``: the humanoid on ODE 0.16 (double precision).

The C file is compiled with gcc against libode the first time it is needed, into a cache folder
outside the repository (``$DCOB_ODE_CACHE``, default ``~/.cache/dcob_jax_ode``), named by the hash
of its source, so an edit recompiles. :func:`available` says whether that works here (tests skip
where libode is absent). :func:`run` takes the 17 PD targets per 5-ms tick and returns the
per-physics-step record as a dict of arrays, the same keys :mod:`benchmarks.ode.mujoco_run`
produces for MuJoCo.
"""

from __future__ import annotations

import ctypes
import hashlib
import math
import os
import pathlib
import shutil
import subprocess

import numpy as np

SOURCE = pathlib.Path(__file__).with_name("humanoid_ode.c")
NUM_JOINTS = 17
NUM_LINKS = 18

# offsets of the per-step record (the HODE_* defines of humanoid_ode.c)
LAYOUT = dict(pos=(0, 3), quat=(3, 4), vel=(7, 3), omega=(10, 3), q=(13, 17), qd=(30, 17),
              tau=(47, 17), floor=(64, 18), slip=(82, 2), nfoot=(84, 2), head=(86, 2),
              ncon=(88, 2), feet=(90, 4), slip_contacts=(94, 2), nfoot_contacts=(96, 2))
NOUT = 98

# the original's ODE settings (spec §6.1); gains of the paper preset (§5.1)
DEFAULTS = dict(kp=5.0, kd=1.6, torque_limit=2.06, dt=0.0002, pd="implicit", world_cfm=1e-5,
                world_erp=0.2, soft_cfm=0.001, bounce=1e-5, bounce_vel=0.1, mu=math.inf,
                max_contacts=10, gravity=9.8)
_PARAM_ORDER = ("kp", "kd", "torque_limit", "dt", "pd", "world_cfm", "world_erp", "soft_cfm",
                "bounce", "bounce_vel", "mu", "max_contacts", "gravity")

_LIB = None
_WHY = None


def _cache_dir() -> pathlib.Path:
    return pathlib.Path(os.environ.get("DCOB_ODE_CACHE",
                                       pathlib.Path.home() / ".cache" / "dcob_jax_ode"))


def _flags() -> tuple[list[str], list[str]]:
    cfg = shutil.which("ode-config")
    if cfg:
        cflags = subprocess.run([cfg, "--cflags"], capture_output=True, text=True).stdout.split()
        libs = subprocess.run([cfg, "--libs"], capture_output=True, text=True).stdout.split()
        return cflags, libs
    return [], ["-lode"]


def load():
    """The compiled library (compiling it if needed); raises RuntimeError with the reason."""
    global _LIB, _WHY
    if _LIB is not None:
        return _LIB
    if _WHY is not None:
        raise RuntimeError(_WHY)
    src = SOURCE.read_bytes()
    tag = hashlib.sha256(src).hexdigest()[:16]
    out = _cache_dir() / f"humanoid_ode_{tag}.so"
    try:
        if not out.exists():
            if shutil.which("gcc") is None:
                raise RuntimeError("gcc not found (needed to build the ODE reference)")
            out.parent.mkdir(parents=True, exist_ok=True)
            cflags, libs = _flags()
            tmp = out.with_suffix(f".{os.getpid()}.tmp")
            r = subprocess.run(["gcc", "-O2", "-shared", "-fPIC", "-o", str(tmp), str(SOURCE),
                                *cflags, *libs, "-lm"], capture_output=True, text=True)
            if r.returncode != 0:
                raise RuntimeError("building the ODE reference failed (is libode-dev "
                                   f"installed?): {r.stderr.strip().splitlines()[-1:]}")
            os.replace(tmp, out)
        lib = ctypes.CDLL(str(out))
    except (OSError, RuntimeError) as err:
        _WHY = str(err)
        raise RuntimeError(_WHY) from None
    dp = ctypes.POINTER(ctypes.c_double)
    lib.hode_run.argtypes = [dp, ctypes.c_int, ctypes.c_int, dp, dp]
    lib.hode_run.restype = ctypes.c_int
    lib.hode_info.argtypes = [dp, dp]
    if lib.hode_nout() != NOUT or lib.hode_nparam() != len(_PARAM_ORDER):
        _WHY = "humanoid_ode.c and reference.py disagree on the record layout"
        raise RuntimeError(_WHY)
    if not lib.hode_double():
        _WHY = "libode is a single-precision build; the reference needs double precision"
        raise RuntimeError(_WHY)
    _LIB = lib
    return lib


def available() -> tuple[bool, str]:
    """(True, '') where the reference builds and loads here, else (False, the reason)."""
    try:
        load()
        return True, ""
    except RuntimeError as err:
        return False, str(err)


def params(**kw) -> np.ndarray:
    """The parameter vector of the C side; keys of :data:`DEFAULTS` override."""
    bad = sorted(set(kw) - set(DEFAULTS))
    if bad:
        raise ValueError(f"unknown ODE reference parameter(s): {', '.join(bad)}")
    p = dict(DEFAULTS, **kw)
    if p["pd"] not in ("implicit", "explicit"):
        raise ValueError(f"pd: {p['pd']!r}; expected 'implicit' or 'explicit'")
    vals = []
    for k in _PARAM_ORDER:
        v = p[k]
        if k == "pd":
            v = 1.0 if v == "implicit" else 0.0
        elif k == "mu" and math.isinf(v):
            v = -1.0  # dInfinity on the C side
        vals.append(float(v))
    return np.asarray(vals, np.float64)


def _ptr(a: np.ndarray):
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


def run(targets, *, substeps: int = 25, **kw) -> dict:
    """Run a command sequence on ODE from the standing pose (§3.5).

    targets: (T, 17) PD targets of J0…J16 per control tick (held for ``substeps`` steps of
    ``dt``). Keyword arguments: :data:`DEFAULTS` (gains, ``pd`` 'implicit' | 'explicit', the
    world and contact settings). Returns per physics step (after it): pos, quat, vel, omega of
    the torso; q, qd, tau of J0…J16; floor (18 raw floor-contact flags of the step's collision);
    slip (L, R foot: mean horizontal travel in the step of the sole-box corners at or below
    z = 1 µm before it, m) and nfoot (their number); slip_contacts, nfoot_contacts (the same for
    ODE's own contact points); head (z, ż); ncon (floor, self); feet (x, y of L12 and L17);
    plus steps (the number run: fewer than T·substeps if the world blew up) and dt.
    """
    lib = load()
    tg = np.ascontiguousarray(targets, np.float64)
    if tg.ndim != 2 or tg.shape[1] != NUM_JOINTS:
        raise ValueError(f"targets: shape {tg.shape}; expected (ticks, 17)")
    p = params(**kw)
    n = tg.shape[0] * substeps
    out = np.zeros((n, NOUT))
    k = lib.hode_run(_ptr(p), tg.shape[0], substeps, _ptr(tg), _ptr(out))
    rec = {key: out[:k, a:a + w].copy() for key, (a, w) in LAYOUT.items()}
    rec["steps"] = k
    rec["dt"] = float(p[_PARAM_ORDER.index("dt")])
    return rec


def info(**kw) -> dict:
    """Mass properties of the ODE robot: total mass, whole-robot COM, per link mass, COM and the
    diagonal of its inertia (body frame)."""
    lib = load()
    out = np.zeros(4 + NUM_LINKS * 7)
    lib.hode_info(_ptr(params(**kw)), _ptr(out))
    links = out[4:].reshape(NUM_LINKS, 7)
    return dict(mass=out[0], com=out[1:4], link_mass=links[:, 0], link_com=links[:, 1:4],
                link_inertia=links[:, 4:7])
