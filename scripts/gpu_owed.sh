#!/usr/bin/env bash
# The GPU runs still owed after session 3 (see docs/humanoid_throughput.md "Not measured" and the
# README), in one call of about 9 minutes on one H100; every part is bounded, so an overrun only
# cuts the later ones:
#  - the skyai preset's humanoid basis set, by the command and sizes of the shipped paper set;
#  - the training pipeline at B = 16384 (and 1, 256), beside bare B = 1024 as this machine's
#    baseline;
#  - the knobs not yet timed on the GPU: 0.5 ms with Newton 4/4, floor-only at 1 ms, CG.
# Results under $OUT: bf/ (copy humanoid_bf_skyai.* into dcob_jax/data/, then run
# scripts/plot_bf_diagnostics.py), JSON lines to append to benchmarks/results/*_h100.jsonl.
set -u
source "$(dirname "$0")/gpu_prelude.sh"
mkdir -p "$OUT/bf"
s "skyai basis set"
timeout ${BF_TIMEOUT:-260} python3 -m dcob_jax.bf_pipeline --preset skyai --seed 0 --episodes 256 \
  --seconds 8 --units 200 --no-plots --out "$OUT/bf" > "$OUT/bf_log.txt" 2>&1
echo "rc=$?"; grep -v "iteration" "$OUT/bf_log.txt" | tail -8 | cut -c1-200
cd benchmarks
BF=../dcob_jax/data/humanoid_bf_paper.dat
s "pipeline 16384, 256, 1 (bare 1024 as the baseline)"
timeout ${T_PIPE:-170} python3 humanoid_throughput.py scaling --batches 1024,16384,256,1 \
  --pipeline-batches 16384,256,1 --ticks 4 --repeats 2 --bf "$BF" \
  --out "$OUT/humanoid_scaling_gpu.jsonl" 2>&1 | grep -v warp | cut -c1-160
s knobs
timeout ${T_KNOBS:-100} python3 humanoid_throughput.py knobs --batch 1024 --ticks 20 --repeats 2 \
  --variants dt_0.5ms_newton_it4_ls4,floor_only_dt_1ms,cg --out "$OUT/humanoid_knobs_gpu.jsonl" 2>&1 | grep -v warp | cut -c1-160
s done
