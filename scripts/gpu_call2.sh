#!/usr/bin/env bash
# GPU session, part 2: the throughput studies. Navigation (Fig. 4 end to end; pipeline versus
# batch size) and the humanoid (bare mjx.step versus the full pipeline versus batch size; the
# simulation knobs; drift of coarser physics steps). JSON lines under $OUT.
set -u
OUT=${OUT:-/tmp/out}
mkdir -p "$OUT"
[ -n "${LOCAL_TEST:-}" ] || python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl
export PYTHONPATH=/tmp/site:$PWD MUJOCO_GL=egl PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,memory.total,driver_version,clocks.sm --format=csv,noheader
BF=${BF:-dcob_jax/data/humanoid_bf_paper.dat}
cd benchmarks
T0=$(date +%s)
s() { echo "== $* after $(( $(date +%s) - T0 )) s"; }
s fig4;    timeout ${T_FIG4:-100} python3 fig4_time.py --no-compact --slots-per-chunk 20000 --out "$OUT/fig4_gpu.jsonl" 2>&1 | grep -v warp | tail -2
s navscale; timeout ${T_NAV:-110} python3 nav_throughput.py --batches ${NAV_BATCHES:-1,16,256,1024,4096} --action-sets DCOB --slots 300 --out "$OUT/nav_gpu.jsonl" 2>&1 | grep -v warp | cut -c1-160
s humscale; timeout ${T_HUM:-260} python3 humanoid_throughput.py scaling --batches ${HUM_BATCHES:-1,32,256,1024,4096,16384} --ticks 20 --bf "../$BF" --out "$OUT/humanoid_scaling_gpu.jsonl" 2>&1 | grep -v warp | cut -c1-160
s knobs;   timeout ${T_KNOBS:-100} python3 humanoid_throughput.py knobs --batch 1024 --ticks 20 --out "$OUT/humanoid_knobs_gpu.jsonl" 2>&1 | grep -v warp | cut -c1-160
s drift;   timeout ${T_DRIFT:-60} python3 humanoid_throughput.py drift --episodes 16 --seconds 2 --out "$OUT/humanoid_drift_gpu.jsonl" 2>&1 | grep -v warp | cut -c1-200
s done
