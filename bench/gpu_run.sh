#!/bin/bash
# The GPU runs of the tether in one command, on a machine with an NVIDIA GPU, Python 3 and JAX (CUDA).
# On a machine without network, MuJoCo and MJX come as wheels in .whl/ (bench/NOTES.md, "Running on a GPU
# machine").
#
#   bash bench/gpu_run.sh OUTDIR [VARIANT,...]
#
# 0. installs this project (bench/gpu_env.sh);
# 1. the acceptance check (bench/gpu_check.py), and the bench_tether.py variants named (compiled alongside the
#    check, timed one by one after it);
# 2. the MuJoCo C baseline on all host cores (bench/c_baseline.py), connect bridle dt 1 ms and rigid dt 5 ms.
# Writes OUTDIR/check.json, OUTDIR/work.tgz (every job's outputs and logs), OUTDIR/profile.json.gz (when the
# "profile" variant ran: a Perfetto/Chrome trace of one run), OUTDIR/c_baseline_connect_dt1.json and
# OUTDIR/c_baseline_rigid_dt5.json.
set -u
OUTDIR=${1:?usage: bash bench/gpu_run.sh OUTDIR [VARIANT,...]}
VARIANTS=${2:-}
mkdir -p "$OUTDIR"
WORK=$(mktemp -d)
trap 'rm -rf "$WORK" ${SITE:+"$SITE"}' EXIT
source "$(dirname "$0")/gpu_env.sh" || exit 1
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
python3 -c "import os, jax, mujoco; from mujoco import mjx; from sweep.registry import available
print('jax', jax.__version__, 'mujoco', mujoco.__version__, 'cores', os.cpu_count(), 'models', available())" \
  2>&1 | grep -v -E "$QUIET"
DEADLINE=${CHECK_DEADLINE_S:-430}
timeout $((DEADLINE + 30)) python3 bench/gpu_check.py --out "$OUTDIR/check.json" --work "$WORK" --deadline $DEADLINE \
  ${VARIANTS:+--bench "$VARIANTS"} 2>&1 | grep -v -E "$QUIET"
rc=${PIPESTATUS[0]}
trace=$(find "$WORK/profile" -name 'perfetto_trace.json.gz' 2>/dev/null | head -1)
[ -n "$trace" ] && cp "$trace" "$OUTDIR/profile.json.gz"
tar czf "$OUTDIR/work.tgz" -C "$WORK" --exclude=profile . 2>/dev/null
if [ -z "${SKIP_C_BASELINE:-}" ]; then
  timeout 60 python3 bench/c_baseline.py --configs 128 --duration 0.2 \
    --out "$OUTDIR/c_baseline_connect_dt1.json" 2>&1 | grep -v -E "$QUIET"
  timeout 60 python3 bench/c_baseline.py --configs 256 --duration 2 --extra $'bridle = "rigid"\ndt_s = 0.005' \
    --out "$OUTDIR/c_baseline_rigid_dt5.json" 2>&1 | grep -v -E "$QUIET"
fi
exit $rc
