"""Figures of a generated humanoid BF set from its files alone (the .json diagnostics and the
held-out sample kept in the .npz): the log-likelihood per EM iteration and the centres on pairs
of joint angles.

    python scripts/plot_bf_diagnostics.py dcob_jax/data/humanoid_bf_paper --out docs
"""

import argparse
import json
import os

import numpy as np

from dcob_jax.bf.plots import plot_centres, plot_em


def main():
    p = argparse.ArgumentParser()
    p.add_argument("stem", help="path without extension, e.g. dcob_jax/data/humanoid_bf_paper")
    p.add_argument("--out", default="docs")
    a = p.parse_args()
    with open(a.stem + ".json") as f:
        meta = json.load(f)
    diag = dict(meta["em"], train_samples=meta["data"]["train_samples"])
    z = np.load(a.stem + ".npz")
    name = os.path.basename(a.stem)
    os.makedirs(a.out, exist_ok=True)
    plot_em(diag, os.path.join(a.out, name + "_em.png"))
    plot_centres(z["mu"], z["x_val_sample"], os.path.join(a.out, name + "_centres.png"))
    print("wrote", os.path.join(a.out, name + "_em.png"), os.path.join(a.out, name + "_centres.png"))


if __name__ == "__main__":
    main()
