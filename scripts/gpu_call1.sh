#!/usr/bin/env bash
# GPU session, part 1: the humanoid's basis functions (random motion on MJX → EM in float64 →
# BF file + diagnostics), then short crawl and jump runs (10 seeds × DCOB, GRID3, GRID5) with it.
# Usage on the device machine: bash scripts/gpu_call1.sh   (writes under $OUT)
set -u
OUT=${OUT:-/tmp/out}
mkdir -p "$OUT/bf"
[ -n "${LOCAL_TEST:-}" ] || python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl
export PYTHONPATH=/tmp/site:$PWD MUJOCO_GL=egl PYTHONUNBUFFERED=1
export DCOB_JAX_CACHE=/tmp/jaxcache
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
python3 -c "import jax, mujoco; from mujoco import mjx; print(jax.__version__, mujoco.__version__, jax.devices())" 2>&1 | grep -v "warp"
T0=$(date +%s)
timeout ${BF_TIMEOUT:-330} python3 -m dcob_jax.bf_pipeline --preset paper --seed 0 \
  --episodes ${EPISODES:-256} --seconds ${SECONDS_PER_EP:-10} --units ${UNITS:-200} --no-plots \
  --out "$OUT/bf" --save-data "$OUT/bf/random_motion_paper_subsample.npz" > "$OUT/bf_log.txt" 2>&1
echo "bf pipeline rc=$? after $(( $(date +%s) - T0 )) s"; tail -5 "$OUT/bf_log.txt"
if [ -f "$OUT/bf/humanoid_bf_paper.dat" ]; then
  timeout ${SHORT_TIMEOUT:-200} python3 scripts/humanoid_short_runs.py --bf "$OUT/bf/humanoid_bf_paper.dat" \
    --seeds ${SEEDS:-10} --episodes ${SHORT_EPISODES:-5} --out "$OUT/short" ${SHORT_SET:-} > "$OUT/short_log.txt" 2>&1
  echo "short runs rc=$? after $(( $(date +%s) - T0 )) s"; tail -c 3000 "$OUT/short_log.txt" | tr '\r' '\n' | tail -4
  tar czf "$OUT/short.tar.gz" -C "$OUT" short && rm -rf "$OUT/short"
fi
ls -la "$OUT" "$OUT/bf"
