"""The lowered tether rollout is the physics: its StableHLO text must not change under a refactor.

The hashes below are of `jax.jit(jax.vmap(program.evaluate)).lower(batch).as_text()` (evaluate with no
prepared step) (no debug or location
info; the module's own name left out) for the smoke structure and the paper structure (1 s), both bridle modes,
float32, a batch of two default rows (the paper structure's lowering takes ~30 s on a 2-core CPU: those two cases
are marked slow). Regenerate them ONLY when the physics, a default or the numerics change on
purpose (and say so in the commit):

    python tests/test_tether_program_identity.py

The text depends on the JAX and MuJoCo versions and on the backend, so the hashes are stored per
(jax, mujoco, platform); under another combination there is nothing recorded to compare with and the test is
skipped with that reason.
"""
from __future__ import annotations

import hashlib
import re
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from jax import enable_x64

if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sweep_models.tether import MODEL

SMOKE = dict(n_links=3, branch_links=1, n_branches=3, dt_s=0.002, duration_s=5.0, record_dt_s=0.02)
PAPER_1S = dict(duration_s=1.0)
CASES = {
    "smoke-connect": {**SMOKE, "bridle": "connect"},
    "smoke-rigid": {**SMOKE, "bridle": "rigid"},
    "paper-1s-connect": {**PAPER_1S, "bridle": "connect"},
    "paper-1s-rigid": {**PAPER_1S, "bridle": "rigid"},
}

# (jax, mujoco, platform) -> {case: sha256 of the lowered text}
HASHES = {
    ('0.7.0', '3.3.7', 'cpu'): {
        'smoke-connect': 'e2f6cecf2829eb539f8c92d3bb73768552f96b513bd48702ddd94fe0641d9f36',
        'smoke-rigid': 'ca6f298bcd844146f58c9a91ef86ee0fd57280baa44e07cb44c74e123ac698cf',
        'paper-1s-connect': '4c3c7a0a8898075ae4203c40188361b3cac4d1a8989f533f13f41fb22a51fb87',
        'paper-1s-rigid': '3e739cae53fbfdc4b0856e01d29585de1662f41de9da323dec70dd3494a3c93e',
    },
}


def versions() -> tuple[str, str, str]:
    return jax.__version__, mujoco.__version__, jax.default_backend()


def lowered_text(static_over: dict) -> str:
    """The recorded programs are float32 (the default precision): built and lowered with x64 off here, whatever
    the process-wide setting (a float64 run earlier in the process turns it on for the process)."""
    with enable_x64(False):
        s = {p.name: p.default for p in MODEL.params if p.static}
        s.update(static_over)
        prog = MODEL.build(s)
        base = {p.name: p.default for p in MODEL.params if not p.static}
        batch = {k: jnp.asarray(np.stack([np.asarray(v, np.float32)] * 2)) for k, v in base.items()}
        text = jax.jit(jax.vmap(lambda t: prog.evaluate(t, None))).lower(batch).as_text(debug_info=False)
    return re.sub(r"^module @\S+", "module", text, count=1, flags=re.M)


def digest(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


@pytest.mark.parametrize("case", [pytest.param(c, marks=pytest.mark.slow) if c.startswith("paper") else c
                                  for c in CASES])
def test_lowered_rollout_unchanged(case):
    recorded = HASHES.get(versions())
    if recorded is None:
        pytest.skip(f"no hashes recorded for jax/mujoco/platform {versions()}")
    assert digest(lowered_text(CASES[case])) == recorded[case], (
        f"the lowered {case} rollout changed: physics, defaults or numerics differ from the recorded program")


if __name__ == "__main__":
    out_dir = Path(sys.argv[1]) if len(sys.argv) > 1 else None
    print(f"    {versions()!r}: {{")
    for name, over in CASES.items():
        text = lowered_text(over)
        if out_dir is not None:
            out_dir.mkdir(parents=True, exist_ok=True)
            (out_dir / f"{name}.mlir").write_text(text)
        print(f"        {name!r}: {digest(text)!r},", flush=True)
    print("    },")
