"""The tables of every smoke study against stored copies: a change meant to keep behaviour (a refactor)
must leave every row, column and status as it was.

The stored tables (tests/golden/) were written by `sweep run` of each study on the pinned CPU stack
(jax 0.7.0, mujoco 3.3.7, float32). Non-float columns (configuration ids, parameters, statuses, flags)
must be equal; floats must be bit-identical on the machine that wrote them, and the comparison allows
rtol 1e-5 so that another x86 CPU (other vector width, other XLA code for it) does not fail it: about 80
float32 ulps. For scale: a 1e-4 relative change of the damping moves 29 of the 75 float metrics of the tether
smoke study by more than that (final pitch by 3.2e-5, overshoot 9.4e-6 relative). NaN must stay NaN.
Regenerate the copies only for an intended change of results, and say so in the commit.
"""
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "tests" / "golden"
STUDIES = ["smoke", "chatter_smoke", "lobes_smoke", "oscillator_demo"]
RTOL = 1e-5


def assert_same_table(got: pd.DataFrame, want: pd.DataFrame, what: str) -> None:
    assert list(got.columns) == list(want.columns), f"{what}: columns differ: " \
        f"{sorted(set(got.columns) ^ set(want.columns))}"
    assert len(got) == len(want), f"{what}: {len(got)} rows, stored {len(want)}"
    for c in want.columns:
        a, b = got[c].to_numpy(), want[c].to_numpy()
        if want[c].dtype.kind == "f":
            a, b = a.astype(float), b.astype(float)
            assert (np.isnan(a) == np.isnan(b)).all(), f"{what}.{c}: NaN in other rows"
            ok = ~np.isnan(b)
            scale = np.max(np.abs(b[ok]), initial=0.0)
            err = np.abs(a[ok] - b[ok])
            bad = err > RTOL * np.abs(b[ok]) + 1e-7 * scale
            assert not bad.any(), f"{what}.{c}: {bad.sum()} values differ, largest {err.max():.3g}"
        else:
            assert [str(x) for x in a] == [str(x) for x in b], f"{what}.{c}: values differ"


@pytest.mark.parametrize("name", STUDIES)
def test_smoke_study_tables_unchanged(name, tmp_path):
    import sweep

    out = tmp_path / name
    got = sweep.run(ROOT / "studies" / f"{name}.toml", out=out, progress=False, figures=False)
    key = ["row"]
    assert_same_table(got.sort_values(key).reset_index(drop=True),
                      pd.read_parquet(GOLDEN / f"{name}.metrics.parquet").sort_values(key).reset_index(drop=True),
                      f"{name} metrics")
    stored_traces = GOLDEN / f"{name}.traces.parquet"
    traces = sweep.load_traces(out)
    assert (traces is not None) == stored_traces.exists(), f"{name}: traces present in only one of the two"
    if traces is not None:
        assert_same_table(traces.sort_values(["row", "step"]).reset_index(drop=True),
                          pd.read_parquet(stored_traces).sort_values(["row", "step"]).reset_index(drop=True),
                          f"{name} traces")
