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

import jax  # noqa: E402  (after the environment above, which JAX reads when it is imported)


@pytest.fixture
def write_study(tmp_path):
    """write_study(text, name="s") -> path of a study file in tmp_path."""

    def _write(text: str, name: str = "s") -> Path:
        p = tmp_path / f"{name}.toml"
        p.write_text(text)
        return p

    return _write


@pytest.fixture
def x64_restored():
    """For a test that runs a float64 study in this process: a float64 run turns x64 on for the whole
    process (sweep.devices.configure), and the tests after it expect the setting they found."""
    before = bool(jax.config.jax_enable_x64)
    yield
    jax.config.update("jax_enable_x64", before)


@pytest.fixture
def fresh_programs():
    """No program kept from earlier tests (sweep.batch.shared_program): for tests of what a run says and
    records while it compiles."""
    from sweep.batch import forget_programs

    forget_programs()




def _jax_settings() -> dict:
    """Every process-wide JAX setting (jax.config) as it reads now."""
    return dict(jax.config.values)


def _restore_and_fail_if_changed(before: dict, who: str) -> None:
    after = _jax_settings()
    changed = {k: (before[k], after[k]) for k in before.keys() & after.keys() if before[k] != after[k]}
    if changed:
        for name, (old, _) in changed.items():
            jax.config.update(name, old)
        pytest.fail(f"{who} left process-wide JAX settings changed (restore them, e.g. in a fixture): "
                    + ", ".join(f"{k}: {a!r} -> {b!r}" for k, (a, b) in sorted(changed.items())), pytrace=False)


# A test that changes a process-wide JAX setting (x64, matmul precision, platforms, the compilation cache...)
# and leaves it changed makes the tests after it depend on the order they run in (a pytest-xdist worker's
# order is not the plain one). Such a test (or a test file, through its module-scoped fixtures) errors at
# teardown, naming what it changed; the settings are put back, so that the tests after it run as they would
# have.
@pytest.fixture(autouse=True)
def jax_settings_unchanged(request):
    before = _jax_settings()
    yield
    _restore_and_fail_if_changed(before, request.node.nodeid)


@pytest.fixture(autouse=True, scope="module")
def jax_settings_unchanged_by_the_file(request):
    before = _jax_settings()
    yield
    _restore_and_fail_if_changed(before, f"{request.node.nodeid} (its module-scoped fixtures)")

