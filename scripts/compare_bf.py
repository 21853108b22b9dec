"""Basis-function sets side by side: ngnet_em.md §6.8's acceptance checks and reports for each
set's diagnostics JSON (what `dcob-ngnet-em` writes beside the .dat), as one Markdown table.

    python scripts/compare_bf.py dcob_jax/data/humanoid_bf_paper.json runs/bf_paper/humanoid_bf_paper.json \
        --names "shipped (8 s)" "spec size (20 s)" [--out docs/bf_sets.md]

Checks that fail their threshold are marked **fails**; the report rows have no threshold."""

from __future__ import annotations

import argparse
import json
import sys


def _rows(d: dict) -> list[tuple[str, str, bool | None]]:
    """(label, value, passes) per row; passes is None for report-only rows."""
    c, data = d["checks"], d["data"]
    tr, va = d["train_log_lik_per_sample"], d["val_log_lik_per_sample"]
    gap = (va - tr) / abs(tr)
    dur = c["durations_from_x0_ticks"]
    em = d["em"]
    n_div = sum(len(x) for x in em.get("divided", []))
    n_del = sum(len(x) for x in em.get("deleted", []))
    return [
        ("random-motion data", f"{data['episodes']} × {data['seconds']:g} s, "
         f"{data['train_samples']:,} train / {data['val_samples']:,} held-out samples", None),
        ("units (190–220)", f"{c['num_units']} ({n_div} divided, {n_del} deleted)",
         190 <= c["num_units"] <= 220),
        ("Σ_k eigenvalues in [1e-12, 1e12]", f"{c['sigma_eig_min']:.2g} … {c['sigma_eig_max']:.3g}",
         bool(c["sigma_symmetric"]) and 1e-12 <= c["sigma_eig_min"] and c["sigma_eig_max"] <= 1e12),
        ("Σφ = 1 on held-out states (1e-12)", f"{c['phi_sum_max_abs_err']:.1e}",
         c["phi_sum_max_abs_err"] <= 1e-12),
        ("held-out vs training log-lik / sample (≤ 5 %)", f"{va:.2f} vs {tr:.2f} ({100 * gap:+.0f} %)",
         abs(gap) <= 0.05),
        ("silent units (< 5 %)", f"{c['silent_units']} of {c['num_units']} "
         f"({100 * c['silent_fraction']:.0f} %)", c["silent_fraction"] < 0.05),
        ("held-out states with max φ > 0.5", f"{100 * c['coverage_max_phi_gt_0p5']:.0f} %", None),
        ("mean max φ (held-out)", f"{c['mean_max_phi']:.3f}", None),
        ("d_n min / median / max", f"{c['d_n']['min']:.2f} / {c['d_n']['median']:.2f} / "
         f"{c['d_n']['max']:.2f}", None),
        ("D_n at the standing state", f"{c['D_n_at_x0']:.2f}", None),
        ("DCOB durations from x(0): median ticks, one-tick share",
         f"{dur['median']:g}, {100 * dur['one_tick_fraction']:.1f} %", None),
        ("data + EM seconds", f"{data['data_seconds']:.0f} + {d['em_seconds']:.0f} "
         f"({d['environment'].get('device_kind', '?')})", None),
    ]


def table(paths: list[str], names: list[str]) -> str:
    sets = [_rows(json.load(open(p))) for p in paths]
    out = ["| check (ngnet_em.md §6.8) | " + " | ".join(names) + " |",
           "|---|" + "---|" * len(names)]
    for i, (label, _, _) in enumerate(sets[0]):
        cells = []
        for rows in sets:
            _, value, ok = rows[i]
            cells.append(value if ok is None else f"{value} {'pass' if ok else '**fails**'}")
        out.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("json", nargs="+", help="diagnostics JSON of each basis set")
    ap.add_argument("--names", nargs="+", help="column names (default: the file names)")
    ap.add_argument("--out", help="also write the table here")
    a = ap.parse_args(argv)
    names = a.names or a.json
    if len(names) != len(a.json):
        ap.error(f"--names: {len(names)} names for {len(a.json)} files")
    text = table(a.json, names)
    sys.stdout.write(text)
    if a.out:
        open(a.out, "w").write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
