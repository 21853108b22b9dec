"""The comparison's numbers from one engine's per-step record (either engine, same code).

Contact flags and their low-pass filter (``humanoid.md`` §7), the fall rule (§10.2), the crawl
return (§10.3, eqs. 36–40) over the sequence's actions, the torso's x/z trajectory per tick,
the foot contact slip per 2 s of foot contact and the feet's net travel.
"""

from __future__ import annotations

import math

import numpy as np

FILTER_A = 1.0 - math.exp(-2.0 * math.pi * 10.0 * 0.0002)  # a = 0.012487743 (§7.2)
INV_Q = 1.25
TOUCH_ON = 0.1
CONTROLLED = (1, 3, 8, 9, 10)


def contact_filter(raw: np.ndarray, dt: float = 0.0002) -> np.ndarray:
    """The §7 filter of every column of raw (steps, bodies) of 0/1 flags: output v2 per step,
    initialised at step 0 by 2/(f·δt) updates (1000 at 0.2 ms) with that step's flag; the
    coefficient and the initialisation follow δt as the task's (dcob_jax.humanoid.rewards)."""
    from dcob_jax.humanoid import rewards

    a = rewards.contact_filter_coefficient(dt)
    raw = np.asarray(raw, np.float64)
    n, b = raw.shape
    v1, v2 = np.zeros(b), np.zeros(b)
    for _ in range(rewards.contact_filter_init_steps(dt)):
        e = raw[0] - v2 - v1 * INV_Q
        v1 = v1 + a * e
        v2 = v2 + a * v1
    out = np.empty_like(raw)
    out[0] = v2
    for k in range(1, n):
        e = raw[k] - v2 - v1 * INV_Q
        v1 = v1 + a * e
        v2 = v2 + a * v1
        out[k] = v2
    return out


def crawl_return(rec: dict, action_starts_ticks, substeps: int, fallen: np.ndarray,
                 lateral: str = "position", step_cost: str = "paper") -> float:
    """The crawl return over the record (§10.3): per step w·(0.01·ċ0x − 0.1·c0y² (or ċ0y²)) −
    the step cost − 4 at the first fallen step of each action, with the task's w = δt/0.2 ms
    (dcob_jax.humanoid.rewards.crawl_step_weight), so returns compare across physics steps."""
    from dcob_jax.humanoid import rewards

    dt = rec["dt"]
    vx, y, vy = rec["vel"][:, 0], rec["pos"][:, 1], rec["vel"][:, 1]
    lat = 0.1 * (y ** 2 if lateral == "position" else vy ** 2)
    if step_cost == "paper":
        cost = 0.1 * np.linalg.norm(rec["tau"][:, list(CONTROLLED)], axis=1) * dt
    else:
        cost = 0.1 * np.linalg.norm(rec["tau"], axis=1) * dt * dt
    r = rewards.crawl_step_weight(dt) * (0.01 * vx - lat) - cost
    n = len(r)
    starts = [int(s) * substeps for s in action_starts_ticks if int(s) * substeps < n] + [n]
    penalty = 0.0
    for a, b in zip(starts[:-1], starts[1:]):
        if fallen[a:b].any():
            penalty += 4.0
    return float(r.sum() - penalty)


def summarise(rec: dict, action_starts_ticks, substeps: int, *, lateral="position",
              step_cost="paper") -> dict:
    """Per-sequence facts: fall (bool) and fall time, torso x/z per tick, slip, feet travel,
    links touching the floor, the crawl return (the caller adds whether the run was cut
    short by a blow-up: the record only holds the steps run)."""
    n = rec["steps"]
    dt = rec["dt"]
    filt = contact_filter(rec["floor"], dt)
    fallen = (filt[:, 0] > TOUCH_ON) | (filt[:, 1] > TOUCH_ON)
    fall_step = int(np.argmax(fallen)) if fallen.any() else None
    nfoot = rec["nfoot"]
    contact_s = float((nfoot > 0).sum() * dt)  # foot-seconds in contact (both feet summed)
    slip_m = float(rec["slip"].sum())
    feet = rec["feet"]
    start = np.array([0.0, 0.033, 0.0, -0.033])
    travel = [float(np.hypot(*(feet[-1, 2 * f:2 * f + 2] - start[2 * f:2 * f + 2])))
              for f in range(2)] if n else [math.nan, math.nan]
    touched = sorted(int(i) for i in np.nonzero(rec["floor"].any(axis=0))[0])
    ticks = np.arange(substeps - 1, n, substeps)
    return dict(
        steps=n, fell=bool(fall_step is not None),
        fall_time_s=None if fall_step is None else round((fall_step + 1) * dt, 6),
        torso_x=rec["pos"][ticks, 0], torso_z=rec["pos"][ticks, 2],
        foot_slip_mm=1000.0 * slip_m / (contact_s / 2.0) if contact_s > 0 else 0.0,
        foot_contact_s=contact_s, feet_travel_mm=1000.0 * float(np.mean(travel)),
        links_touching=touched, torso_dx_mm=1000.0 * float(rec["pos"][-1, 0]) if n else math.nan,
        ret=crawl_return(rec, action_starts_ticks, substeps, fallen, lateral, step_cost))


def torso_rms_mm(a: dict, b: dict) -> float:
    """RMS over ticks of the torso x/z distance between two summaries (common length)."""
    n = min(len(a["torso_x"]), len(b["torso_x"]))
    if n == 0:
        return math.nan
    dx = a["torso_x"][:n] - b["torso_x"][:n]
    dz = a["torso_z"][:n] - b["torso_z"][:n]
    return 1000.0 * float(np.sqrt(np.mean(dx ** 2 + dz ** 2)))
