#!/usr/bin/env bash
# GPU session 3, part 2, two jobs side by side (the short run is latency-bound at 30 worlds):
#  - the short crawl run (10 seeds × DCOB, GRID3, GRID5, 3 episodes, paper preset, shipped BF set)
#    given the whole call this time (session 1's 200 s limit stopped it at 63 of 90 episodes);
#  - the skyai preset's basis set, by the same command and sizes as the shipped paper set.
set -u
OUT=${OUT:-/tmp/out}
mkdir -p "$OUT/bf"
[ -n "${LOCAL_TEST:-}" ] || python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_MEM_FRACTION=0.45
unset MUJOCO_GL  # the image has no EGL libraries: with MUJOCO_GL=egl, importing mujoco fails
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader 2>/dev/null
T0=$(date +%s)
timeout ${SHORT_TIMEOUT:-380} python3 scripts/humanoid_short_runs.py --tasks crawl --seeds ${SEEDS:-10} \
  --episodes ${SHORT_EPISODES:-3} --out "$OUT/short/crawl" > "$OUT/short_crawl.log" 2>&1 &
timeout ${BF_TIMEOUT:-330} python3 -m dcob_jax.bf_pipeline --preset skyai --seed 0 \
  --episodes ${EPISODES:-256} --seconds ${SECONDS_PER_EP:-8} --units ${UNITS:-200} --no-plots \
  --out "$OUT/bf" > "$OUT/bf_log.txt" 2>&1
echo "bf pipeline rc=$? after $(( $(date +%s) - T0 )) s"; grep -v "iteration" "$OUT/bf_log.txt" | tail -12
wait
echo "short crawl done after $(( $(date +%s) - T0 )) s"
tail -c 1500 "$OUT/short_crawl.log" | tr '\r' '\n' | tail -2 | cut -c1-600
tar czf "$OUT/short.tar.gz" -C "$OUT" short short_crawl.log && rm -rf "$OUT/short" "$OUT/short_crawl.log"
ls -la "$OUT" "$OUT/bf"
