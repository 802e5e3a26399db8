#!/bin/bash
# The engine's overhead on a GPU (bench/bench_engine_overhead.py: sweep.run with and without the progress
# bars and the report, against the bare compiled chunks), for a light and a heavier oscillator row.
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
for steps in 2000 20000; do
  SWEEP_CACHE_MIN_COMPILE_S=0 python3 bench/bench_engine_overhead.py --rows 131072 --steps $steps --repeats 3 \
    2>&1 | grep -v -i warp | tee -a "$OUTDIR/engine_overhead.txt"
done
