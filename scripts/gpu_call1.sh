#!/usr/bin/env bash
# GPU session, part 1: the humanoid's basis functions (random motion on MJX → EM in float64 →
# BF file + diagnostics), then short crawl and jump runs (10 seeds × DCOB, GRID3, GRID5) with it;
# the two tasks run side by side (at 30 worlds the GPU is latency-bound, so they overlap).
# Usage on the device machine: bash scripts/gpu_call1.sh   (writes under $OUT)
set -u
source "$(dirname "$0")/gpu_prelude.sh"
mkdir -p "$OUT/bf"
python3 -c "import jax, mujoco; from mujoco import mjx; print(jax.__version__, mujoco.__version__, jax.devices())" 2>&1 | grep -v "warp"
timeout ${BF_TIMEOUT:-270} python3 -m dcob_jax.bf_pipeline --preset paper --seed 0 \
  --episodes ${EPISODES:-256} --seconds ${SECONDS_PER_EP:-8} --units ${UNITS:-200} --no-plots \
  --out "$OUT/bf" --save-data "$OUT/bf/random_motion_paper_subsample.npz" > "$OUT/bf_log.txt" 2>&1
echo "bf pipeline rc=$? after $(( $(date +%s) - T0 )) s"; grep -v "iteration" "$OUT/bf_log.txt" | tail -12
if [ -f "$OUT/bf/humanoid_bf_paper.dat" ]; then
  export XLA_PYTHON_CLIENT_MEM_FRACTION=0.45
  for task in crawl jump; do
    timeout ${SHORT_TIMEOUT:-200} python3 scripts/humanoid_short_runs.py --bf "$OUT/bf/humanoid_bf_paper.dat" \
      --tasks $task --seeds ${SEEDS:-10} --episodes ${SHORT_EPISODES:-3} --out "$OUT/short/$task" \
      ${SHORT_SET:-} > "$OUT/short_$task.log" 2>&1 &
  done
  wait
  echo "short runs done after $(( $(date +%s) - T0 )) s"
  for task in crawl jump; do tail -c 1500 "$OUT/short_$task.log" | tr '\r' '\n' | tail -2 | cut -c1-600; done
  tar czf "$OUT/short.tar.gz" -C "$OUT" short short_crawl.log short_jump.log && rm -rf "$OUT/short" "$OUT"/short_*.log
fi
ls -la "$OUT" "$OUT/bf"
