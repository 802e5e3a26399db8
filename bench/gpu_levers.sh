#!/bin/bash
# The tether's speed levers on a GPU in one command each (bench/NOTES.md, "GPU: the lever commands"), each
# ending within about 9 minutes. On a machine without network, MuJoCo and MJX come as wheels in .whl/ and
# warp-lang from .whl/ or a folder on PYTHONPATH (bench/NOTES.md, "Running on a GPU machine").
#
#   bash bench/gpu_levers.sh OUTDIR [jax]   # JAX levers + the accuracy table of dt and n_links
#   bash bench/gpu_levers.sh OUTDIR warp    # MuJoCo Warp: the acceptance check with --backend warp + its variants
#
# jax:  bench/accuracy.py (dt 1/2/3/5 ms and 8/12/16 links against the CPU float64 reference, the programs run
#       together) with the bench_tether.py variants $LEVERS compiled alongside and timed one by one after it;
#       writes OUTDIR/accuracy.json, OUTDIR/accuracy.md, OUTDIR/profile.json.gz, OUTDIR/work_jax.tgz.
# warp: bench/gpu_check.py --backend warp with the variants $WARP_LEVERS; writes OUTDIR/check_warp.json and
#       OUTDIR/work_warp.tgz.
# At most 4 programs compile at once (bench/jobs.py); LEVERS_DEADLINE_S (default 480) bounds the jobs;
# ACCURACY_VARIANTS picks accuracy.py's variants (default all); SMALL=1 runs every job on the small structures
# (a check of this script on any machine, no GPU needed).
set -u
OUTDIR=${1:?usage: bash bench/gpu_levers.sh OUTDIR [jax|warp]}
WHAT=${2:-jax}
LEVERS=${LEVERS:-base,newton1,newton1_ls1,b16384,unroll5,cmdbuf_loops,profile}
WARP_LEVERS=${WARP_LEVERS:-warp,warp_b16384,warp_rigid5}
DEADLINE=${LEVERS_DEADLINE_S:-480}
ACCURACY_VARIANTS=${ACCURACY_VARIANTS:-}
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
    timeout $((DEADLINE + 30)) python3 bench/accuracy.py --out "$OUTDIR/accuracy.json" --work "$WORK" \
      --deadline "$DEADLINE" --bench "$LEVERS" ${ACCURACY_VARIANTS:+--variants "$ACCURACY_VARIANTS"} $SMALL_FLAG \
      2>&1 | grep -v -E "$QUIET"
    rc=${PIPESTATUS[0]}
    trace=$(find "$WORK/profile" -name 'perfetto_trace.json.gz' 2>/dev/null | head -1)
    [ -n "$trace" ] && cp "$trace" "$OUTDIR/profile.json.gz" \
      && python3 bench/profile_summary.py "$OUTDIR/profile.json.gz" --steps 50 2>&1 | grep -v -E "$QUIET"
    tar czf "$OUTDIR/work_jax.tgz" -C "$WORK" --exclude=profile . 2>/dev/null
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
