#!/bin/bash
# The engine's overhead on a GPU (bench/bench_engine_overhead.py: sweep.run with and without the progress
# bars and the report, against the bare compiled chunks), for oscillator rows of three costs.
#
#   bash bench/gpu_engine.sh OUTDIR
#
# Writes OUTDIR/engine_overhead.txt.
set -u
OUTDIR=${1:?usage: bash bench/gpu_engine.sh OUTDIR}
mkdir -p "$OUTDIR"
trap 'rm -rf ${SITE:+"$SITE"}' EXIT
source "$(dirname "$0")/gpu_env.sh" || exit 1
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee "$OUTDIR/engine_overhead.txt"
python3 -c "import jax, numpy, pandas, pyarrow; print('jax', jax.__version__, 'numpy', numpy.__version__, 'pandas',
pandas.__version__, 'pyarrow', pyarrow.__version__)" | tee -a "$OUTDIR/engine_overhead.txt"
# a row of 2000, 20,000 and 100,000 RK4 steps: the engine's share shrinks as a row gets dearer
for spec in 2000:3 20000:3 100000:2; do
  SWEEP_CACHE_MIN_COMPILE_S=0 timeout 150 python3 bench/bench_engine_overhead.py --rows 131072 \
    --steps ${spec%%:*} --repeats ${spec##*:} 2>&1 | grep -v -i warp | tee -a "$OUTDIR/engine_overhead.txt"
done
