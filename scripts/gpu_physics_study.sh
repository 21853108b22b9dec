#!/usr/bin/env bash
# The GPU part of the physics study (issue 13 items 1, 4): one call of about 8 minutes on one
# GPU machine (16 host cores). Every part is bounded by a timeout, so an overrun cuts only the
# later ones. JSON lines under $OUT (append them to benchmarks/results/humanoid_physics_gpu.jsonl):
#  1. MJX bare tick at 2048 worlds: the spec's default model (all pairs, 0.2 ms, Newton 10/10)
#     and the candidates (explicit pairs; 0.5 / 1 ms; Newton 4/4);
#  2. native MuJoCo (the shared formulation, mujoco.rollout) on the host's cores: the whole
#     grid {all, pairs} x {0.2, 0.5, 1 ms} x {Newton 10/10, 4/4} at 16 threads, 256 worlds,
#     and the default setting at 1 and 8 threads;
#  3. the native backend's whole task tick (callback + JAX task arithmetic) at 16 threads, JAX
#     on the CPU (the callback is host code; a GPU JAX would copy the batch every tick);
#  4. XLA command buffers for MJX's loops at small batch: the same bare tick with XLA_FLAGS
#     unset (XLA's default), --xla_gpu_enable_command_buffer= (off) and with WHILE and
#     CONDITIONAL added (loops captured), at 1 and 64 worlds.
#     bash scripts/gpu_physics_study.sh        (from the repository root)
set -u
source "$(dirname "$0")/gpu_prelude.sh"
cd benchmarks
J="$OUT/humanoid_physics_gpu.jsonl"
f() { grep -v warp | cut -c1-220; }
s "1. MJX at 2048 worlds"
timeout ${T_MJX:-270} python3 humanoid_physics.py mjx --batches 2048 --ticks 8 --repeats 2 \
  --variants all_0.2ms_newton10,pairs_0.2ms_newton10,pairs_0.2ms_newton4,pairs_0.5ms_newton10,pairs_0.5ms_newton4,pairs_1ms_newton4,all_0.5ms_newton4 \
  --out "$J" 2>&1 | f
s "2. native, $(nproc) cores"
timeout ${T_NATIVE:-90} python3 humanoid_physics.py native --threads 16 --batch 256 --ticks 20 \
  --repeats 2 --out "$J" 2>&1 | f
timeout 40 python3 humanoid_physics.py native --threads 1,8 --batch 256 --ticks 10 --repeats 1 \
  --variants all_0.2ms_newton10,pairs_0.5ms_newton4 --out "$J" 2>&1 | f
s "3. native task tick"
JAX_PLATFORMS=cpu timeout ${T_TASK:-60} python3 humanoid_physics.py task --threads 16 --batch 256 --ticks 20 \
  --repeats 2 --out "$J" 2>&1 | f
s "4. command buffers"
for cb in default off loops; do
  case $cb in
    default) flags="" ;;
    off) flags="--xla_gpu_enable_command_buffer=" ;;
    loops) flags="--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,WHILE,CONDITIONAL" ;;
  esac
  XLA_FLAGS="$flags" timeout ${T_CB:-60} python3 humanoid_physics.py mjx --batches 1,64 --ticks 20 \
    --repeats 3 --variants pairs_0.2ms_newton10 --out "$J" 2>&1 | f
done
s done
