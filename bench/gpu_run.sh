#!/bin/bash
# The GPU runs of the tether in one command, on a machine with an NVIDIA GPU, Python 3 and JAX (CUDA).
# On a machine without network, MuJoCo and MJX come as wheels in .whl/ (bench/NOTES.md, "Running on a GPU
# machine").
#
#   bash bench/gpu_run.sh OUTDIR [VARIANT,...]
#
# 0. installs this project (its models register through the entry-point group sweep.models): editable when
#    MuJoCo MJX is importable already, else with the wheels of .whl/ into a temporary folder on PYTHONPATH;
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
SITE=
trap 'rm -rf "$WORK" ${SITE:+"$SITE"}' EXIT
# Building this project needs a setuptools that builds wheels (>= 70.1, or an older one with the wheel
# package); where the python has none, pip builds in isolation with a setuptools wheel from .whl/.
if python3 -c "import setuptools.command.bdist_wheel" 2>/dev/null || python3 -c "import setuptools, wheel" 2>/dev/null
then BUILD=(--no-build-isolation)
else BUILD=(--find-links .whl)
fi
if python3 -c "import mujoco.mjx" 2>/dev/null; then
  python3 -m pip install -q --no-deps "${BUILD[@]}" -e . || exit 1
else
  SITE=$(mktemp -d)
  python3 -m pip install -q --no-index --no-deps "${BUILD[@]}" --target "$SITE" .whl/*.whl . || exit 1
  export PYTHONPATH=$SITE${PYTHONPATH:+:$PYTHONPATH}
fi
export PYTHONUNBUFFERED=1
export SWEEP_CACHE_DIR=${SWEEP_CACHE_DIR:-$HOME/.cache/sweep-engine/jax}
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
python3 -c "import os, jax, mujoco; from mujoco import mjx; from sweep.registry import available
print('jax', jax.__version__, 'mujoco', mujoco.__version__, 'cores', os.cpu_count(), 'models', available())" \
  2>&1 | grep -v -i warp
DEADLINE=${CHECK_DEADLINE_S:-430}
timeout $((DEADLINE + 30)) python3 bench/gpu_check.py --out "$OUTDIR/check.json" --work "$WORK" --deadline $DEADLINE \
  ${VARIANTS:+--bench "$VARIANTS"} 2>&1 | grep -v -i "warp\|tensorflow"
rc=${PIPESTATUS[0]}
trace=$(find "$WORK/profile" -name 'perfetto_trace.json.gz' 2>/dev/null | head -1)
[ -n "$trace" ] && cp "$trace" "$OUTDIR/profile.json.gz"
tar czf "$OUTDIR/work.tgz" -C "$WORK" --exclude=profile . 2>/dev/null
if [ -z "${SKIP_C_BASELINE:-}" ]; then
  timeout 60 python3 bench/c_baseline.py --configs 128 --duration 0.2 \
    --out "$OUTDIR/c_baseline_connect_dt1.json" 2>&1 | grep -v -i warp
  timeout 60 python3 bench/c_baseline.py --configs 256 --duration 2 --extra $'bridle = "rigid"\ndt_s = 0.005' \
    --out "$OUTDIR/c_baseline_rigid_dt5.json" 2>&1 | grep -v -i warp
fi
exit $rc
