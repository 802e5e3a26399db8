"""`sweep --version`: the package's version and its stack, from the installed packages' metadata."""
from importlib import metadata

import pytest

from sweep.cli import main


def test_version_names_the_package_and_its_stack(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    out = capsys.readouterr().out.strip()
    assert out.startswith(f"sweep {metadata.version('sweep-engine')} (python 3.")
    for pkg in ("jax", "jaxlib", "mujoco", "mujoco-mjx", "optax"):
        assert f"{pkg} {metadata.version(pkg)}" in out, out
