import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("SWEEP_CACHE_DIR", str(ROOT / ".pytest_cache" / "jax-cache"))


@pytest.fixture
def write_study(tmp_path):
    """write_study(text, name="s") -> path of a study file in tmp_path."""

    def _write(text: str, name: str = "s") -> Path:
        p = tmp_path / f"{name}.toml"
        p.write_text(text)
        return p

    return _write
