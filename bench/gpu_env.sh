# Sourced by the GPU scripts: installs this project (its models register through the entry-point group
# sweep.models): editable when MuJoCo MJX is importable already, else with the wheels of .whl/ (MuJoCo,
# MJX, plotly; bench/NOTES.md, "Running on a GPU machine") into a temporary folder $SITE put on PYTHONPATH
# (the caller removes it).
SITE=
# Building this project needs a setuptools that builds wheels (>= 70.1, or an older one with the wheel
# package); where the python has none, pip builds in isolation with a setuptools wheel from .whl/.
if python3 -c "import setuptools.command.bdist_wheel" 2>/dev/null || python3 -c "import setuptools, wheel" 2>/dev/null
then BUILD=(--no-build-isolation)
else BUILD=(--find-links .whl)
fi
if python3 -c "import mujoco.mjx, plotly" 2>/dev/null; then
  python3 -m pip install -q --no-deps "${BUILD[@]}" -e . || return 1
else
  SITE=$(mktemp -d)
  python3 -m pip install -q --no-index --no-deps "${BUILD[@]}" --target "$SITE" .whl/*.whl . || return 1
  export PYTHONPATH=$SITE${PYTHONPATH:+:$PYTHONPATH}
fi
export PYTHONUNBUFFERED=1
export SWEEP_CACHE_DIR=${SWEEP_CACHE_DIR:-$HOME/.cache/sweep-engine/jax}
