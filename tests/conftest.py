import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("SWEEP_CACHE_DIR", str(ROOT / ".pytest_cache" / "jax-cache"))
# The same persistent compilation cache for the tests that compile without a run (evaluate_rows,
# batched_program, jax.jit): JAX reads these when it is imported. A run sets them again, to the same.
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", os.environ["SWEEP_CACHE_DIR"])
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", os.environ.get("SWEEP_CACHE_MIN_COMPILE_S", "1.0"))


@pytest.fixture
def write_study(tmp_path):
    """write_study(text, name="s") -> path of a study file in tmp_path."""

    def _write(text: str, name: str = "s") -> Path:
        p = tmp_path / f"{name}.toml"
        p.write_text(text)
        return p

    return _write


@pytest.fixture
def fresh_programs():
    """No program kept from earlier tests (sweep.batch.shared_program): for tests of what a run says and
    records while it compiles."""
    from sweep.batch import forget_programs

    forget_programs()
