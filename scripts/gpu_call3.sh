#!/usr/bin/env bash
# GPU session 3, part 1: the throughput figures still owed after sessions 1–2. Humanoid: bare
# mjx.step and the full pipeline at B = 4096 and 16384 (16384 over 8 ticks to fit the call);
# (plus bare B = 1024 again, so that a different card is compared with itself); the physics-step knobs (0.5 ms, 1 ms, floor-only at 1 ms) at B = 1024; the navigation
# device-scaling benchmark on one GPU (its 1-device baseline). JSON lines under $OUT.
set -u
OUT=${OUT:-/tmp/out}
mkdir -p "$OUT"
[ -n "${LOCAL_TEST:-}" ] || python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
unset MUJOCO_GL  # the image has no EGL libraries: with MUJOCO_GL=egl, importing mujoco fails
nvidia-smi --query-gpu=name,memory.total,driver_version,clocks.sm --format=csv,noheader 2>/dev/null
BF=${BF:-dcob_jax/data/humanoid_bf_paper.dat}
cd benchmarks
T0=$(date +%s)
s() { echo "== $* after $(( $(date +%s) - T0 )) s"; }
s "humanoid scaling 1024 bare (this card's baseline) and 4096"
timeout ${T_4096:-190} python3 humanoid_throughput.py scaling --batches 1024,4096 --pipeline-batches 4096 \
  --ticks 20 --repeats 2 --bf "../$BF" --out "$OUT/humanoid_scaling_gpu.jsonl" 2>&1 | grep -v warp | cut -c1-200
s humanoid scaling 16384
timeout ${T_16384:-180} python3 humanoid_throughput.py scaling --batches 16384 --pipeline-batches 16384 \
  --ticks 8 --repeats 2 --bf "../$BF" --out "$OUT/humanoid_scaling_gpu.jsonl" 2>&1 | grep -v warp | cut -c1-200
s knobs
timeout ${T_KNOBS:-110} python3 humanoid_throughput.py knobs --batch 1024 --ticks 20 --repeats 2 \
  --variants ${KNOBS:-dt_0.5ms,dt_1ms,dt_0.5ms_newton_it4_ls4} --out "$OUT/humanoid_knobs_gpu.jsonl" 2>&1 | grep -v warp | cut -c1-200
[ "${T_DEV:-0}" -gt 0 ] && s device scaling && \
timeout ${T_DEV:-0} python3 device_scaling.py --per-device 1024 --total 4096 --slots 200 \
  --out "$OUT/device_scaling_gpu.jsonl" 2>&1 | grep -v warp | cut -c1-200
s done
