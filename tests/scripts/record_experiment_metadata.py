"""Record the run metadata and fingerprint of the experiments of tests/metadata_cases.py, which
the task and action-set registries must reproduce exactly. Run once, from the repository root,
with the code as it was before the registries (commit cf5fd54):

    PYTHONPATH=$PWD python tests/scripts/record_experiment_metadata.py

Writes tests/data/experiment_metadata.json: name -> {metadata (as written to disk, in order),
fingerprint}.
"""

import json
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
from metadata_cases import CASES  # noqa: E402

from dcob_jax.results.io import json_default  # noqa: E402
from dcob_jax.runner.checkpoint import fingerprint  # noqa: E402

OUT = os.path.join(os.path.dirname(__file__), "..", "data", "experiment_metadata.json")


def record(make) -> dict:
    exp = make()
    meta = json.loads(json.dumps(exp.metadata, default=json_default))
    return dict(metadata=meta, fingerprint=fingerprint(exp, 100))


def main():
    out = {name: record(make) for name, make in CASES.items()}
    with open(OUT, "w") as f:
        json.dump(out, f, indent=1, default=json_default)
        f.write("\n")


if __name__ == "__main__":
    main()
