"""The suite's own guards (tests/conftest.py): a test that leaves a process-wide JAX setting changed errors,
naming the test and the setting, and the tests after it see the setting as it was."""
import subprocess
import sys
from pathlib import Path

TESTS = Path(__file__).resolve().parent

CONFTEST = f"""
import importlib.util
spec = importlib.util.spec_from_file_location("suite_conftest", {str(TESTS / "conftest.py")!r})
suite = importlib.util.module_from_spec(spec)
spec.loader.exec_module(suite)
jax_settings_unchanged = suite.jax_settings_unchanged
jax_settings_unchanged_by_the_file = suite.jax_settings_unchanged_by_the_file
"""

LEAKS = """
import jax
import pytest


def test_leaves_x64_on():
    jax.config.update("jax_enable_x64", True)


def test_after_it_sees_x64_off():
    assert not jax.config.jax_enable_x64


@pytest.fixture(scope="module")
def precision_for_the_file():
    jax.config.update("jax_default_matmul_precision", "highest")


def test_uses_a_module_fixture_that_leaks(precision_for_the_file):
    pass
"""


def test_a_leaked_jax_setting_is_an_error_naming_the_test_and_the_setting(tmp_path):
    (tmp_path / "conftest.py").write_text(CONFTEST)
    (tmp_path / "test_leaks.py").write_text(LEAKS)
    p = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:xdist",
                        str(tmp_path / "test_leaks.py")], cwd=tmp_path, capture_output=True, text=True,
                       timeout=300)
    out = p.stdout + p.stderr
    assert p.returncode == 1, out
    assert "test_leaks.py::test_leaves_x64_on left process-wide JAX settings changed" in out, out
    assert "jax_enable_x64: False -> True" in out, out
    assert "test_leaks.py (its module-scoped fixtures) left process-wide JAX settings changed" in out, out
    assert "jax_default_matmul_precision: None -> 'highest'" in out, out
    assert "3 passed, 2 errors" in out, out  # test_after_it_sees_x64_off passed: the setting was put back
