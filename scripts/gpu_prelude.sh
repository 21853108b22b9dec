# Sourced by the scripts/gpu_*.sh scripts, run from the repository root on the device machine:
# installs the MuJoCo/MJX wheels carried in .whl/ (skip with LOCAL_TEST=1), sets the environment,
# prints the card, and defines s "label" (elapsed-time marker). Sets OUT (default /tmp/out), CARD, T0.
OUT=${OUT:-/tmp/out}
mkdir -p "$OUT"
[ -n "${LOCAL_TEST:-}" ] || python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
unset MUJOCO_GL  # the image has no EGL libraries: with MUJOCO_GL=egl, importing mujoco fails
CARD=$(nvidia-smi --query-gpu=name --format=csv,noheader 2>/dev/null | head -1)
nvidia-smi --query-gpu=name,memory.total,driver_version,clocks.sm --format=csv,noheader 2>/dev/null
T0=$(date +%s)
s() { echo "== $* after $(( $(date +%s) - T0 )) s"; }
