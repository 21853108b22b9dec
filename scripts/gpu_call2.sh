#!/usr/bin/env bash
# GPU session, part 2: the throughput studies, one measurement at a time. Navigation: Fig. 4 end
# to end. Humanoid: bare mjx.step versus the full pipeline versus batch size; simulation knobs;
# drift of coarser physics steps. Navigation pipeline versus batch size. JSON lines under $OUT.
set -u
source "$(dirname "$0")/gpu_prelude.sh"
BF=${BF:-dcob_jax/data/humanoid_bf_paper.dat}
cd benchmarks
s fig4
timeout ${T_FIG4:-90} python3 fig4_time.py --no-compact --slots-per-chunk 40000 --out "$OUT/fig4_gpu.jsonl" 2>&1 | grep -v warp | cut -c1-300
s humanoid scaling
timeout ${T_HUM:-300} python3 humanoid_throughput.py scaling --batches ${HUM_BATCHES:-1,32,256,1024,4096,16384} \
  --pipeline-batches ${PIPE_BATCHES:-32,1024,16384} --ticks ${TICKS:-20} --bf "../$BF" \
  --out "$OUT/humanoid_scaling_gpu.jsonl" 2>&1 | grep -v warp | cut -c1-200
s knobs
timeout ${T_KNOBS:-90} python3 humanoid_throughput.py knobs --batch 1024 --ticks ${TICKS:-20} \
  --variants ${KNOBS:-floor_only,newton_it4_ls4,dt_1ms,floor_only_dt_1ms} --out "$OUT/humanoid_knobs_gpu.jsonl" 2>&1 | grep -v warp | cut -c1-200
s drift
timeout ${T_DRIFT:-70} python3 humanoid_throughput.py drift --episodes 16 --seconds 2 --out "$OUT/humanoid_drift_gpu.jsonl" 2>&1 | grep -v warp | cut -c1-300
s nav scaling
timeout ${T_NAV:-50} python3 nav_throughput.py --batches ${NAV_BATCHES:-256,4096} --action-sets DCOB --slots 500 --out "$OUT/nav_gpu.jsonl" 2>&1 | grep -v warp | cut -c1-200
s done
