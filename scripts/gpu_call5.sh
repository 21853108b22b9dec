#!/usr/bin/env bash
# GPU session 3, the one call its device time allowed (gpu_call3.sh and gpu_call4.sh did not get a
# machine in time): the short crawl run first (10 seeds × DCOB, GRID3, GRID5, 3 episodes, paper
# preset, shipped BF set), then the owed throughput figures, each bounded so that an early part's
# overrun only cuts the later ones: bare and pipeline at B = 4096, the physics-step knobs at
# B = 1024, bare and pipeline at B = 16384. Off an H100, bare B = 1024 is rerun as this card's
# baseline. JSON lines and the run's files under $OUT.
set -u
source "$(dirname "$0")/gpu_prelude.sh"
BF=dcob_jax/data/humanoid_bf_paper.dat
s "short crawl"
timeout ${SHORT_TIMEOUT:-210} python3 scripts/humanoid_short_runs.py --tasks crawl --seeds 10 \
  --episodes ${SHORT_EPISODES:-3} --out "$OUT/short/crawl" > "$OUT/short_crawl.log" 2>&1
echo "rc=$?"; tail -c 1500 "$OUT/short_crawl.log" | tr '\r' '\n' | grep -v warp | tail -3 | cut -c1-300
tar czf "$OUT/short.tar.gz" -C "$OUT" short short_crawl.log && rm -rf "$OUT/short" "$OUT/short_crawl.log"
cd benchmarks
case "$CARD" in *H100*) B4096=4096 ;; *) B4096=1024,4096 ;; esac
s "humanoid scaling $B4096"
timeout ${T_4096:-120} python3 humanoid_throughput.py scaling --batches $B4096 --pipeline-batches 4096 \
  --ticks 8 --repeats 2 --bf "../$BF" --out "$OUT/humanoid_scaling_gpu.jsonl" 2>&1 | grep -v warp | cut -c1-160
s knobs
timeout ${T_KNOBS:-90} python3 humanoid_throughput.py knobs --batch 1024 --ticks 20 --repeats 2 \
  --variants dt_0.5ms,dt_1ms,dt_0.5ms_newton_it4_ls4 --out "$OUT/humanoid_knobs_gpu.jsonl" 2>&1 | grep -v warp | cut -c1-160
s "humanoid scaling 16384"
timeout ${T_16384:-140} python3 humanoid_throughput.py scaling --batches 16384 --pipeline-batches 16384 \
  --ticks 4 --repeats 2 --bf "../$BF" --out "$OUT/humanoid_scaling_gpu.jsonl" 2>&1 | grep -v warp | cut -c1-160
s done
