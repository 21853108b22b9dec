#!/usr/bin/env bash
# The project's GPU jobs, one sub-command each, run from the repository root on a GPU machine:
#
#   bash scripts/gpu.sh bf [PRESET..]   the humanoid's basis sets (default paper; e.g. paper skyai):
#                                       random motion on the host's cores (native engine, the same
#                                       physics; ENGINE=mjx for MJX on the GPU), EM in float64 on the
#                                       GPU, BF file and diagnostics under $OUT/bf (EPISODES=256
#                                       SECONDS_PER_EP=20 UNITS=200: the spec's size; the shipped set
#                                       used 8 s); T_BF per preset (default 270 s)
#   bash scripts/gpu.sh short-runs BF   short crawl and jump runs (10 seeds x DCOB, GRID3, GRID5,
#                                       3 episodes) with the BF file BF, side by side
#   bash scripts/gpu.sh throughput      the throughput studies: Fig. 4 end to end; humanoid bare
#                                       mjx.step vs the full pipeline vs batch size; simulation knobs;
#                                       drift of coarser physics steps; navigation pipeline vs batch
#   bash scripts/gpu.sh owed            what is still owed to a GPU (README, docs/humanoid_throughput.md
#                                       "Not measured"; the basis sets: `bf paper skyai`): the pipeline at
#                                       B = 16384, 256, 1 beside bare B = 1024; the knobs not yet timed
#   bash scripts/gpu.sh parts TASK S..  figure parts on the machine's CPU cores (native backend, long-run
#                                       setting, E = 1, gathered decisions): one process per seed list
#                                       S as --seeds reads it (5-5 is seed 5 alone; 5 is seeds 0-4),
#                                       e.g. 5-5 6-6 7-7 8-8 9-9, resuming what runs/parts_TASK holds (carry
#                                       it), stopping after MAX_MINUTES (default 8); the folder comes
#                                       back as $OUT/parts_TASK.tar.gz (split into 15 MB pieces if
#                                       larger). BG_BF=paper (or skyai, or "paper skyai", or 1 for
#                                       both) makes those basis sets meanwhile, one after the other
#                                       (as `bf`: data on BF_THREADS=4 host cores, EM on the GPU,
#                                       spec size 256 x 20 s; all within T_BF); PART_ARGS: more
#                                       dcob-humanoid flags (e.g. --episodes 3 for a trial; or
#                                       "--init-from runs/parts_crawl/s0-4 runs/parts_crawl/s5-9" to
#                                       split wider local parts into one-seed parts 0-0 … 9-9, one
#                                       process per core; rejoin them locally with --init-from)
#   bash scripts/gpu.sh physics         the physics study (issue 13): MJX at 2048 worlds (all pairs vs
#                                       explicit pairs, 0.2/0.5/1 ms, Newton 10/10 vs 4/4); native MuJoCo
#                                       on the host's cores (16, 8, 1 threads); the native task tick;
#                                       XLA command buffers at 1 and 64 worlds (about 8 minutes)
#
# Every part is bounded by `timeout` (T_* variables), so an overrun only cuts the later parts.
# Results go under $OUT (default /tmp/out): JSON lines to append to benchmarks/results/*_<card>.jsonl,
# BF sets to copy into dcob_jax/data/ (then run scripts/plot_bf_diagnostics.py), run folders as tars.
#
# Set-up: installs the MuJoCo/MJX wheels carried in .whl/ (skip with LOCAL_TEST=1; on a machine
# with the package installed, e.g. pip install -e '.[mjx,cuda]', LOCAL_TEST=1 is all you need).
set -u
SELF="$(cd "$(dirname "$0")" && pwd)/$(basename "$0")"
cd "$(dirname "$SELF")/.."
job=${1:-}
case "$job" in bf|short-runs|throughput|owed|physics|parts) ;; *) sed -n "2,32p" "$SELF"; exit 2 ;; esac
OUT=${OUT:-/tmp/out}
mkdir -p "$OUT"
[ -n "${LOCAL_TEST:-}" ] || python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
unset MUJOCO_GL  # the image has no EGL libraries: with MUJOCO_GL=egl, importing mujoco fails
CARD=$(nvidia-smi --query-gpu=name --format=csv,noheader 2>/dev/null | head -1)
nvidia-smi --query-gpu=name,memory.total,driver_version,clocks.sm --format=csv,noheader 2>/dev/null
python3 -c "import jax; print('jax', jax.__version__, jax.devices())"
T0=$(date +%s)
s() { echo "== $* after $(( $(date +%s) - T0 )) s"; }
NGNET_EM=(python3 -c 'import sys; from dcob_jax.apps.ngnet_em import main; sys.exit(main(sys.argv[1:]))')
HUM=(python3 -c 'import sys; from dcob_jax.apps.humanoid import main; sys.exit(main(sys.argv[1:]))')
quiet() { grep -v "Failed to import" | cut -c1-${WIDTH:-200}; }  # MJX's warp lines; long JSON lines
BF=${BF:-dcob_jax/data/humanoid_bf_paper.dat}

case "$job" in
bf)
  shift; [ $# -gt 0 ] || set -- paper
  mkdir -p "$OUT/bf" runs/bf  # relative: the paths recorded in the set's JSON
  for preset in "$@"; do
    s "$preset basis set (data on ${ENGINE:-native}, EM on the GPU)"
    timeout ${T_BF:-270} "${NGNET_EM[@]}" --preset "$preset" --seed 0 --episodes ${EPISODES:-256} \
      --seconds ${SECONDS_PER_EP:-20} --units ${UNITS:-200} --backend ${ENGINE:-native} \
      --threads ${THREADS:-$(nproc)} --no-plots --out runs/bf \
      --save-data "runs/bf/random_motion_${preset}_subsample.npz" > "$OUT/bf_log_$preset.txt" 2>&1
    echo "rc=$?"; grep -v "iteration" "$OUT/bf_log_$preset.txt" | grep -v "Failed to import" | tail -12 | cut -c1-200
  done
  # the set, its metadata and (if the EM ran out of time) its checkpoint; not the full data file
  # (≈ 0.2 GB at the spec's size: regenerate it with the same command where the fit goes on)
  find runs/bf -maxdepth 1 -name 'humanoid_bf_*' ! -name '*_data.npz' -exec cp {} "$OUT/bf/" \;
  cp runs/bf/random_motion_*_subsample.npz "$OUT/bf/" 2>/dev/null
  ;;
short-runs)
  bf=${2:-$BF}
  export XLA_PYTHON_CLIENT_MEM_FRACTION=0.45  # two processes share the card
  for task in crawl jump; do
    timeout ${T_SHORT:-200} "${HUM[@]}" --task $task --bf "$bf" --seeds ${SEEDS:-10} \
      --episodes ${SHORT_EPISODES:-3} --ticks-per-chunk 500 --out "$OUT/short/$task" ${SHORT_SET:-} \
      > "$OUT/short_$task.log" 2>&1 &
  done
  wait
  s "short runs done"
  for task in crawl jump; do tail -c 1500 "$OUT/short_$task.log" | tr '\r' '\n' | tail -2 | cut -c1-600; done
  tar czf "$OUT/short.tar.gz" -C "$OUT" short short_crawl.log short_jump.log && rm -rf "$OUT/short" "$OUT"/short_*.log
  ;;
throughput)
  s fig4
  timeout ${T_FIG4:-90} python3 -m benchmarks.fig4_time --no-compact --ticks-per-chunk 40000 \
    --out "$OUT/fig4_gpu.jsonl" 2>&1 | WIDTH=300 quiet
  s humanoid scaling
  timeout ${T_HUM:-300} python3 -m benchmarks.humanoid_throughput scaling \
    --batches ${HUM_BATCHES:-1,32,256,1024,4096,16384} --pipeline-batches ${PIPE_BATCHES:-32,1024,16384} \
    --ticks ${TICKS:-20} --bf "$BF" --out "$OUT/humanoid_scaling_gpu.jsonl" 2>&1 | quiet
  s knobs
  timeout ${T_KNOBS:-90} python3 -m benchmarks.humanoid_throughput knobs --batch 1024 --ticks ${TICKS:-20} \
    --variants ${KNOBS:-floor_only,newton_it4_ls4,dt_1ms,floor_only_dt_1ms} \
    --out "$OUT/humanoid_knobs_gpu.jsonl" 2>&1 | quiet
  s drift
  timeout ${T_DRIFT:-70} python3 -m benchmarks.humanoid_throughput drift --episodes 16 --seconds 2 \
    --out "$OUT/humanoid_drift_gpu.jsonl" 2>&1 | WIDTH=300 quiet
  s nav scaling
  timeout ${T_NAV:-50} python3 -m benchmarks.nav_throughput --batches ${NAV_BATCHES:-256,4096} \
    --action-sets DCOB --ticks 500 --out "$OUT/nav_gpu.jsonl" 2>&1 | quiet
  ;;
owed)
  s "pipeline 16384, 256, 1 (bare 1024 as the baseline)"
  timeout ${T_PIPE:-170} python3 -m benchmarks.humanoid_throughput scaling --batches 1024,16384,256,1 \
    --pipeline-batches 16384,256,1 --ticks 4 --repeats 2 --bf "$BF" \
    --out "$OUT/humanoid_scaling_gpu.jsonl" 2>&1 | WIDTH=160 quiet
  s knobs
  timeout ${T_KNOBS:-100} python3 -m benchmarks.humanoid_throughput knobs --batch 1024 --ticks 20 --repeats 2 \
    --variants dt_0.5ms_newton_it4_ls4,floor_only_dt_1ms,cg --out "$OUT/humanoid_knobs_gpu.jsonl" 2>&1 | WIDTH=160 quiet
  s "EM iteration at the spec's data size"
  timeout ${T_EM:-90} python3 -m benchmarks.ngnet_em --samples 50000,460800 \
    --out "$OUT/ngnet_em_gpu.jsonl" 2>&1 | WIDTH=300 quiet
  ;;
parts)
  task=${2:?task}; shift 2
  dir=runs/parts_$task
  mkdir -p "$dir"
  if [ -n "${BG_BF:-}" ]; then
    # the basis sets one after the other beside the parts: data on BF_THREADS host cores (native
    # engine; the parts take one core each), EM on the GPU; the whole loop bounded by T_BF
    bf_presets=$BG_BF; [ "$bf_presets" = 1 ] && bf_presets="paper skyai"
    for p in $bf_presets; do mkdir -p "runs/bf_$p"; done
    ( deadline=$(( $(date +%s) + ${T_BF:-570} ))
      for p in $bf_presets; do
        left=$(( deadline - $(date +%s) )); [ $left -gt 30 ] || break
        timeout $left "${NGNET_EM[@]}" --preset $p --seed 0 --episodes ${EPISODES:-256} --seconds ${SECONDS_PER_EP:-20} \
          --units ${UNITS:-200} --backend ${ENGINE:-native} --threads ${BF_THREADS:-4} --no-plots \
          --out "runs/bf_$p" > "runs/bf_$p/log.txt" 2>&1
      done ) &
  fi
  # each part pinned to its own THREADS cores (parts i: CPUs i*THREADS …), so that XLA gives it a
  # pool that narrow and the parts do not contend (8-15 % on the 2-core CPU, docs/humanoid_throughput.md);
  # PIN=0, or fewer cores than the parts need, leaves them unpinned
  nt=${THREADS:-2}; cpu=0; pin=${PIN:-1}; [ $(( $# * nt )) -le "$(nproc)" ] || pin=0
  for seeds in "$@"; do
    mkdir -p "$dir/s$seeds"
    cpus=(); [ "$pin" = 1 ] && cpus=(--cpus "$cpu-$(( cpu + nt - 1 ))")
    JAX_PLATFORMS=cpu timeout ${T_PART:-585} "${HUM[@]}" --task "$task" --seeds "$seeds" --backend native \
      --long-run --threads $nt "${cpus[@]}" --ticks-per-chunk ${SLOTS:-2000} --max-minutes ${MAX_MINUTES:-8} \
      --out "$dir/s$seeds" ${PART_ARGS:-} >> "$dir/s$seeds/log.txt" 2>&1 &
    cpu=$(( cpu + nt ))
  done
  wait
  s "parts done"
  for seeds in "$@"; do echo "seeds $seeds:"; tr '\r' '\n' < "$dir/s$seeds/log.txt" | grep -v "Failed to import" | grep -E "^\[|chunk|error|stopped" | tail -3 | cut -c1-240; done
  if [ -n "${BG_BF:-}" ]; then
    for p in $bf_presets; do grep -v iteration "runs/bf_$p/log.txt" | tail -6 | cut -c1-240; tar czf "$OUT/bf_$p.tar.gz" --exclude='*_data.npz' -C runs "bf_$p"; done
  fi
  tar czf "/tmp/parts_$task.tar.gz" "$dir"
  if [ "$(stat -c %s "/tmp/parts_$task.tar.gz")" -gt 15000000 ]; then
    split -b 15000000 "/tmp/parts_$task.tar.gz" "$OUT/parts_$task.tar.gz.part-"
  else
    cp "/tmp/parts_$task.tar.gz" "$OUT/"
  fi
  ;;
physics)
  J="$OUT/humanoid_physics_gpu.jsonl"
  s "1. MJX at 2048 worlds"
  timeout ${T_MJX:-270} python3 -m benchmarks.humanoid_physics mjx --batches 2048 --ticks 8 --repeats 2 \
    --variants all_0.2ms_newton10,pairs_0.2ms_newton10,pairs_0.2ms_newton4,pairs_0.5ms_newton10,pairs_0.5ms_newton4,pairs_1ms_newton4,all_0.5ms_newton4 \
    --out "$J" 2>&1 | quiet
  s "2. native, $(nproc) cores"
  timeout ${T_NATIVE:-90} python3 -m benchmarks.humanoid_physics native --threads 16 --batch 256 --ticks 20 \
    --repeats 2 --out "$J" 2>&1 | quiet
  timeout 40 python3 -m benchmarks.humanoid_physics native --threads 1,8 --batch 256 --ticks 10 --repeats 1 \
    --variants all_0.2ms_newton10,pairs_0.5ms_newton4 --out "$J" 2>&1 | quiet
  s "3. native task tick"
  JAX_PLATFORMS=cpu timeout ${T_TASK:-60} python3 -m benchmarks.humanoid_physics task --threads 16 --batch 256 --ticks 20 \
    --repeats 2 --out "$J" 2>&1 | quiet
  s "4. command buffers"
  for cb in default off loops; do
    case $cb in
      default) flags="" ;;
      off) flags="--xla_gpu_enable_command_buffer=" ;;
      loops) flags="--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,WHILE,CONDITIONAL" ;;
    esac
    XLA_FLAGS="$flags" timeout ${T_CB:-60} python3 -m benchmarks.humanoid_physics mjx --batches 1,64 --ticks 20 \
      --repeats 3 --variants pairs_0.2ms_newton10 --out "$J" 2>&1 | quiet
  done
  ;;
esac
s done
ls -la "$OUT"
