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
    ('0.11.2', '4.0.1', 'cpu'): {
        'smoke-connect': '466e2cad3eeebc80e0b49651c2cdf77554bbac0379638bd482bb09cc6969c8bd',
        'smoke-rigid': '2bc0b65ff6b47bd2a77d7835abfce49dad8f283d381060d07489aadcd7180dae',
        'paper-1s-connect': '7040fedaa3cc636b0beac9e90e93d067ceb8c7b87998186d3a551b94b14aae34',
        'paper-1s-rigid': '2e9f4d50e7020083d721ea3d89c6c2646d9b47a3e7f2dd38d0c92bae011e5558',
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
