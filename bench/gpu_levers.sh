#!/bin/bash
# The tether's speed levers on a GPU in one command each (bench/NOTES.md, "GPU: the lever commands"), each
# ending within about 9 minutes. On a machine without network, MuJoCo and MJX come as wheels in .whl/ and
# warp-lang from .whl/ or a folder on PYTHONPATH (bench/NOTES.md, "Running on a GPU machine").
#
#   bash bench/gpu_levers.sh OUTDIR [jax]   # JAX levers: bench/gpu_levers.py (GPU_LEVERS picks them)
#   bash bench/gpu_levers.sh OUTDIR warp    # MuJoCo Warp: the acceptance check with --backend warp + its variants
#
# jax:  bench/gpu_levers.py: each lever in its own worker, at most two compiling at once, timed alone the moment
#       it is compiled; writes OUTDIR/levers/levers.jsonl and levers.md as results come.
# warp: bench/gpu_check.py --backend warp with the variants $WARP_LEVERS; writes OUTDIR/check_warp.json and
#       OUTDIR/work_warp.tgz (at most 4 programs compile at once, bench/jobs.py).
# LEVERS_DEADLINE_S (default 480) bounds the jobs; SMALL=1 runs every job on the small structures (a check of
# this script on any machine, no GPU needed).
set -u
OUTDIR=${1:?usage: bash bench/gpu_levers.sh OUTDIR [jax|warp]}
WHAT=${2:-jax}
WARP_LEVERS=${WARP_LEVERS:-warp,warp_b16384,warp_rigid5}
DEADLINE=${LEVERS_DEADLINE_S:-480}
SMALL_FLAG=${SMALL:+--small}
mkdir -p "$OUTDIR"
WORK=$(mktemp -d)
trap 'rm -rf "$WORK" ${SITE:+"$SITE"}' EXIT
source "$(dirname "$0")/gpu_env.sh" || exit 1
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader 2>/dev/null || echo "no nvidia-smi"
python3 -c "import os, jax, mujoco; from mujoco import mjx
print('jax', jax.__version__, 'mujoco', mujoco.__version__, 'cores', os.cpu_count())" 2>&1 | grep -v -E "$QUIET"
case "$WHAT" in
  jax)
    # every lever in its own worker, timed the moment it is compiled (bench/gpu_levers.py); the accuracy of a
    # lever is measured on the CPU (bench/accuracy.py)
    timeout $((DEADLINE + 30)) python3 bench/gpu_levers.py --out "$OUTDIR/levers" --deadline "$DEADLINE" \
      ${GPU_LEVERS:+--levers "$GPU_LEVERS"} $SMALL_FLAG 2>&1 | grep -v -E "$QUIET"
    rc=${PIPESTATUS[0]}
    ;;
  warp)
    if [ -n "$WARP_PROBLEM" ]; then echo "warp: $WARP_PROBLEM"; exit 2; fi
    python3 -c "import warp; print('warp-lang', warp.__version__)" 2>&1 | grep -v -E "$QUIET" | tail -1
    timeout $((DEADLINE + 30)) python3 bench/gpu_check.py --backend warp --out "$OUTDIR/check_warp.json" \
      --work "$WORK" --deadline "$DEADLINE" --bench "$WARP_LEVERS" $SMALL_FLAG 2>&1 | grep -v -E "$QUIET"
    rc=${PIPESTATUS[0]}
    tar czf "$OUTDIR/work_warp.tgz" -C "$WORK" . 2>/dev/null
    ;;
  *) echo "unknown: $WHAT (jax or warp)"; exit 2 ;;
esac
exit $rc
