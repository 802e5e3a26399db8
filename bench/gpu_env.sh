# Sourced by the GPU scripts: installs this project (its models register through the entry-point group
# sweep.models) unless it imports already: editable when MuJoCo MJX is importable already, else with the
# wheels of .whl/ (MuJoCo, MJX, plotly; bench/NOTES.md, "Running on a GPU machine") into a temporary folder
# $SITE put on PYTHONPATH (the caller removes it).
SITE=
# Building this project needs a setuptools that builds wheels (>= 70.1, or an older one with the wheel
# package); where the python has none, pip builds in isolation with a setuptools wheel from .whl/.
if python3 -c "import setuptools.command.bdist_wheel" 2>/dev/null || python3 -c "import setuptools, wheel" 2>/dev/null
then BUILD=(--no-build-isolation)
else BUILD=(--find-links .whl)
fi
if python3 -c "import mujoco.mjx, sweep, sweep_models.tether" >/dev/null 2>&1; then
  :  # this project, MuJoCo and MJX import already (installed, or on PYTHONPATH): nothing to install
elif python3 -c "import mujoco.mjx, plotly" >/dev/null 2>&1; then
  python3 -m pip install -q --no-deps "${BUILD[@]}" -e . || return 1
else
  SITE=$(mktemp -d)
  python3 -m pip install -q --no-index --no-deps "${BUILD[@]}" --target "$SITE" .whl/*.whl . || return 1
  export PYTHONPATH=$SITE${PYTHONPATH:+:$PYTHONPATH}
fi
export PYTHONUNBUFFERED=1
# Import notices left out of the scripts' output (MJX's probe for warp-lang where it is absent, TensorFlow's);
# a line that merely names warp (the warp lever variants) stays.
export QUIET='^Failed to import (warp|mujoco_warp)|tensorflow'
# MuJoCo Warp (the tether's backend = "warp"): from the wheels above or from a folder already on PYTHONPATH
# ("" where it runs, else why not)
WARP_PROBLEM=$(python3 -c "from sweep_models.tether.backend import problem; from sweep_models.tether.options import Backend
print(problem(Backend.WARP) or 'none')" 2>/dev/null | tail -1)
case "$WARP_PROBLEM" in none) WARP_PROBLEM= ;; "") WARP_PROBLEM="the project's tether model does not import" ;; esac
export WARP_PROBLEM
export SWEEP_CACHE_DIR=${SWEEP_CACHE_DIR:-$HOME/.cache/sweep-engine/jax}
