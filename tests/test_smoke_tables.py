"""The tables of every smoke study against stored copies: a change meant to keep behaviour (a refactor)
must leave every row, column and status as it was.

The studies run here in float64 (`precision = "float64"`, the same programs as the float32 default but
for the dtype), so that the comparison is about the code, not about the CPU: float32 results differ
between x86 CPUs by ~1e-6 of a column's scale (other vector widths, other XLA code), and quantities that
are zero by symmetry (the tether's roll, lateral offsets, the bridle gap) differ there by their whole
value. In float64 the stored tables (tests/golden/, written by `python tests/test_smoke_tables.py --write`
on jax 0.11.2, mujoco 4.0.1, mujoco-mjx 3.17.0) are bit-identical on the machine that wrote them (the tables
written before on jax 0.7.0 / mujoco 3.3.7 differed from them by at most 3.1e-12 in the tether's bridle gap
(mm), 1.7e-13 relative in the lobes, 1.6e-15 relative in the chatter, nothing in the oscillator; rewritten
for the tether's swing-feedback parameters, new columns at their defaults, the old columns equal within the
tolerance below, the tether's config_id new with its new parameters), and
the comparison allows rtol 1e-7 plus 1e-9 x max(1, the column's largest magnitude), in the column's
unit: far above float64 rounding carried through a 5 s tether run (the GPU's float64 agrees with the CPU's
to 2e-9 deg after 60 s), far below any change of the code's results. Non-float columns (configuration ids,
parameters, statuses, flags) must be equal; NaN must stay NaN.
Regenerate the copies only for an intended change of results, and say so in the commit.
"""
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "tests" / "golden"
STUDIES = ["smoke", "chatter_smoke", "lobes_smoke", "oscillator_demo"]
RTOL = 1e-7
ATOL = 1e-9  # x max(1, the column's largest magnitude)
OVERRIDES = ["precision=float64"]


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
            bad = err > RTOL * np.abs(b[ok]) + ATOL * max(1.0, scale)
            assert not bad.any(), f"{what}.{c}: {bad.sum()} values differ, largest {err.max():.3g}"
        else:
            assert [str(x) for x in a] == [str(x) for x in b], f"{what}.{c}: values differ"


@pytest.mark.parametrize("name", STUDIES)
def test_smoke_study_tables_unchanged(name, tmp_path, x64_restored):
    import sweep

    out = tmp_path / name
    got = sweep.run(ROOT / "studies" / f"{name}.toml", out=out, overrides=OVERRIDES, progress=False, figures=False)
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


def write_golden() -> None:
    """Run every smoke study (float64) and store its tables as the new reference."""
    import tempfile

    import sweep

    with tempfile.TemporaryDirectory() as tmp:
        for name in STUDIES:
            out = Path(tmp) / name
            sweep.run(ROOT / "studies" / f"{name}.toml", out=out, overrides=OVERRIDES, progress=False,
                      figures=False).to_parquet(GOLDEN / f"{name}.metrics.parquet", index=False)
            traces = sweep.load_traces(out)
            if traces is not None:
                traces.to_parquet(GOLDEN / f"{name}.traces.parquet", index=False)


if __name__ == "__main__":
    import sys

    if sys.argv[1:] != ["--write"]:
        sys.exit("usage: python tests/test_smoke_tables.py --write   (regenerates tests/golden/)")
    write_golden()
