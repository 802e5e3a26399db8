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

from sweep_models.tether import backend as _tether_backend  # noqa: E402
from sweep_models.tether.options import Backend as _Backend  # noqa: E402

# MJX loads MuJoCo Warp or not once per process (the first tether build decides: models/tether/backend.py);
# each test process loads it where warp-lang is installed, so the Warp backend's tests run in any worker
if not _tether_backend.problem(_Backend.WARP):
    _tether_backend.import_mjx(_Backend.WARP)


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
    process (sweep.compute.devices.configure), and the tests after it expect the setting they found."""
    before = bool(jax.config.jax_enable_x64)
    yield
    jax.config.update("jax_enable_x64", before)


@pytest.fixture
def fresh_programs():
    """No program kept from earlier tests (sweep.compute.batch.shared_program): for tests of what a run says and
    records while it compiles."""
    from sweep.compute.batch import forget_programs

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


# ---- the suite in parallel (pytest-xdist) ----
# `python -m pytest` runs the tests in one worker process per core (at most MAX_WORKERS), a test file to a
# worker: its module-scoped fixtures hold compiled programs (an MJX trace and compile is 10-70 s on a 2-core
# CPU), which a file split over workers would trace once per worker. A file that is long for another reason
# splits itself into groups of tests that share nothing (`pytest.mark.xdist_group`, test_user_paths.py).
# The longest groups start first (EXPECTED_S), so that no long file is left to run alone at the end.
# One test file (or one test) named on the command line runs in this process, paying no worker start.
# Set here, not in `addopts`, so that `-p no:xdist` still works (addopts' `-n` would be an unknown option);
# `-n 0` runs everything in this process, `-n N` / `--dist ...` given on the command line are kept.
MAX_WORKERS = 4  # each worker traces and holds its own programs, and an XLA compile already uses several cores
# seconds of the longest groups in one process on the 2-core CPU with nothing else running (bench/NOTES.md,
# "The test suite's time"); a group missing here starts after these, in file order (a stale number costs
# balance, never a result)
EXPECTED_S = {
    "tests/test_user_paths.py:tether": 134,
    "tests/test_user_paths.py:others": 122,
    "tests/test_tether_physics.py": 77,
    "tests/test_tune_steady.py": 69,
    "tests/test_tune_tether.py": 61,
    "tests/test_tether_precision.py": 50,
    "tests/test_report.py": 45,
    "tests/test_engine_ray.py": 39,
    "tests/test_smoke_tables.py": 36,
    "tests/test_tune.py": 30,
    "tests/test_chatter_ik.py": 27,
    "tests/test_bench_accuracy.py": 26,
}


@pytest.hookimpl(tryfirst=True)
def pytest_cmdline_main(config):
    opt = config.option
    if not config.pluginmanager.hasplugin("xdist") or hasattr(config, "workerinput"):
        return  # no xdist, or this is a worker
    if opt.numprocesses is not None or opt.tx:
        return
    if opt.dist != "no" or config.getoption("usepdb") or opt.collectonly:
        return
    targets = {str(a).split("::")[0] for a in config.args}
    if len(targets) == 1 and targets.pop().endswith(".py"):
        return
    n = min(os.cpu_count() or 1, MAX_WORKERS)
    if n > 1:
        opt.numprocesses, opt.dist, opt.loadscopereorder = n, "loadgroup", False


@pytest.hookimpl(optionalhook=True)
def pytest_configure_node(node):
    """A worker parses the command line again, where the dist mode set above is not: tell it."""
    node.workerinput["dist"] = node.config.option.dist


def _group(item) -> str:
    mark = item.get_closest_marker("xdist_group")
    return mark.args[0] if mark and mark.args else item.nodeid.split("::")[0]


def pytest_collection_modifyitems(config, items):
    if not hasattr(config, "workerinput"):
        return  # not a worker: the plain order
    if config.workerinput.get("dist") == "loadgroup":
        config.option.loadgroup = True  # the worker sends each test's group (at its collection's end)
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(_group(item)))
    first = {}
    for i, item in enumerate(items):
        first.setdefault(_group(item), i)
    items.sort(key=lambda it: (-EXPECTED_S.get(_group(it), 0.0), first[_group(it)]))
