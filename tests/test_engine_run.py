"""End-to-end runs of the analytic oscillator: exact values, padding, chunking, divergence, traces, store."""
import json

import numpy as np
import pandas as pd
import pytest

import sweep

STUDY = """
model = "oscillator"
name = "osc"
[fixed]
x0_m = 0.5
duration_s = 4.0
[grid]
omega_rad_s = [1.0, 2.5, 4.0]
zeta = [0.0, 0.05, 0.3, 1.0, 1.7]
n_steps = [400, 800]
[output]
traces = 7
"""


def numpy_exact(omega, zeta, x0, t):
    """Independent closed form in float64 (textbook cases written out separately)."""
    out = []
    for w, z in zip(omega, zeta):
        if z < 1:
            wd = w * np.sqrt(1 - z * z)
            out.append(x0 * np.exp(-z * w * t) * (np.cos(wd * t) + z * w / wd * np.sin(wd * t)))
        elif z == 1:
            out.append(x0 * np.exp(-w * t) * (1 + w * t))
        else:
            s = w * np.sqrt(z * z - 1)
            r1, r2 = -z * w + s, -z * w - s
            out.append(x0 * (r1 * np.exp(r2 * t) - r2 * np.exp(r1 * t)) / (r1 - r2))
    return np.array(out)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    d = tmp_path_factory.mktemp("ref")
    (d / "osc.toml").write_text(STUDY)
    df = sweep.run(d / "osc.toml", out=d / "out", progress=False)
    return d, df


def test_exact_values_and_row_order(reference):
    d, df = reference
    assert list(df["row"]) == list(range(30)) and (df["status"] == "ok").all()
    ref = numpy_exact(df["omega_rad_s"], df["zeta"], 0.5, 4.0)
    np.testing.assert_allclose(df["x_exact_m"], ref, rtol=0, atol=2e-6)
    np.testing.assert_allclose(df["x_final_m"], ref, rtol=0, atol=2e-5)  # RK4 at omega*dt <= 0.04
    # row order of the table: grid, first key slowest
    assert list(df["omega_rad_s"][:10]) == [1.0] * 10
    assert list(df["n_steps"][:4]) == [400, 800, 400, 800]


def test_chunking_and_padding_do_not_change_results(reference, tmp_path):
    d, ref = reference
    for chunk in (1, 4, 7):  # 15 rows per bucket: 7 leaves a padded last chunk of 1
        df = sweep.run(d / "osc.toml", out=tmp_path / f"c{chunk}", chunk=chunk, progress=False)
        pd.testing.assert_frame_equal(df, ref)
        m = json.loads((tmp_path / f"c{chunk}" / "manifest.json").read_text())
        assert m["chunk_sizes"] == {"0": chunk, "1": chunk}
        assert len(list((tmp_path / f"c{chunk}" / "metrics").glob("part-*.parquet"))) == 2 * -(-15 // chunk)


def test_dataset_readable_by_pandas_and_pyarrow(reference):
    d, df = reference
    direct = pd.read_parquet(d / "out" / "metrics").sort_values("row").reset_index(drop=True)
    pd.testing.assert_frame_equal(direct[df.columns], df, check_dtype=False)
    import pyarrow.dataset as ds
    assert ds.dataset(d / "out" / "metrics").count_rows() == 30


def test_traces_long_format(reference):
    d, df = reference
    tr = sweep.load_traces(d / "out")
    assert sorted(tr["row"].unique()) == list(range(7))
    one = tr[tr["row"] == 2]
    assert list(one["step"]) == list(range(401))  # n_steps 400 + the initial state
    assert one["config_id"].iloc[0] == df.loc[2, "config_id"]
    np.testing.assert_allclose(one["t_s"].iloc[-1], 4.0, rtol=1e-6)
    np.testing.assert_allclose(one["x_m"].iloc[-1], df.loc[2, "x_final_m"], rtol=1e-6)
    np.testing.assert_allclose(one["x_m"].iloc[0], 0.5)


def test_manifest_records_what_a_rerun_needs(reference):
    d, _ = reference
    m = json.loads((d / "out" / "manifest.json").read_text())
    assert m["study"]["text"] == STUDY and len(m["study"]["sha256"]) == 64
    assert m["versions"]["jax"] and m["device"]["platform"] == "cpu"
    assert m["jax_flags"]["x64"] is False and m["finished_at"]
    assert all(c["state"] == "done" for c in m["chunks"].values())
    units = {c["name"]: c["unit"] for c in m["columns"]["metrics"]}
    assert units["x_final_m"] == "m"


def test_diverging_rows_are_flagged_and_the_rest_finishes(write_study, tmp_path):
    path = write_study("""
model = "oscillator"
[fixed]
omega_rad_s = 100.0
duration_s = 10.0
n_steps = 1000
[grid]
zeta = [0.1, -10.0, 0.2]
""")
    df = sweep.run(path, out=tmp_path / "o", chunk=2, progress=False)
    assert list(df["status"]) == ["ok", "diverged", "ok"]
    assert not np.isfinite(df.loc[1, "x_final_m"])
    np.testing.assert_allclose(df.loc[[0, 2], "x_exact_m"], numpy_exact([100.0] * 2, [0.1, 0.2], 1.0, 10.0), atol=1e-6)


def test_rerun_is_complete_at_once_changed_study_grows_force_restarts(write_study, tmp_path, capsys):
    path = write_study(STUDY)
    out = tmp_path / "o"
    first = sweep.run(path, out=out, progress=False)
    capsys.readouterr()
    again = sweep.run(path, out=out, progress=False)  # nothing left to do: same table
    pd.testing.assert_frame_equal(first, again)
    assert "is already complete (30 rows of this study version); nothing to compute" in capsys.readouterr().err
    path.write_text(STUDY.replace("x0_m = 0.5", "x0_m = 0.6"))  # every config_id changes: nothing to keep
    grown = sweep.run(path, out=out, progress=False)
    assert "0 rows kept (same config_id), 30 rows no longer in the study set aside (kept in the folder), " \
           "30 to compute" in capsys.readouterr().err
    np.testing.assert_allclose(grown["x_exact_m"], first["x_exact_m"] * 1.2, rtol=1e-5, atol=1e-7)
    forced = sweep.run(path, out=out, force=True, progress=False)
    pd.testing.assert_frame_equal(forced, grown)
    assert "30 new, 0 resumed" in capsys.readouterr().err


def test_shared_prepare_matches_per_row_evaluation():
    """Program.shared/prepare: work done once per distinct combination gives the same rows."""
    import jax.numpy as jnp
    from sweep.model import Metric, ModelBase, Output, Param, Program
    from sweep.compute.buckets import make_buckets
    from sweep.compute.runner import BucketRunner

    class Toy(ModelBase):
        name = "toy"
        params = (Param("a", "-", 1.0), Param("b", "-", 1.0))
        metrics = (Metric("y", "-"),)

        def build(self, static):
            heavy = lambda a: jnp.sin(a) ** 2 + a  # noqa: E731
            shared = Program(evaluate=lambda p, prep: Output({"y": prep["h"] * p["b"]}), shared=("a",),
                             prepare=lambda s: {"h": heavy(s["a"])})
            plain = Program(evaluate=lambda p, prep: Output({"y": heavy(p["a"]) * p["b"]}))
            return shared if static.get("mode") == "shared" else plain

    import jax
    rng = np.random.default_rng(0)
    table = pd.DataFrame({"row": np.arange(50), "config_id": [f"{i}" for i in range(50)],
                          "a": rng.choice([0.1, 0.7, 2.0], 50), "b": rng.normal(size=50)})
    model = Toy()
    bucket = make_buckets(model, table)[0]
    shared = BucketRunner(model, bucket, jax.devices(), program=model.build({"mode": "shared"}))
    plain = BucketRunner(model, bucket, jax.devices(), program=model.build({}))
    rows = np.arange(50)
    a = shared.run_chunk(table, rows, 64, None).metrics
    b = plain.run_chunk(table, rows, 64, None).metrics
    np.testing.assert_allclose(a["y"], b["y"], rtol=1e-6)
    # 3 distinct values padded to 4, not 64 (the key goes on with the inputs' shapes and dtypes)
    assert [k[:3] for k in shared.batched.executables] == [("shared", 64, 4)]


def test_a_structure_run_again_in_the_process_is_not_traced_or_compiled_again(write_study, tmp_path, capsys,
                                                                               monkeypatch, fresh_programs):
    """sweep.run of a structure this process ran before reuses its program (sweep.compute.batch.shared_program):
    no trace, no compile, 0 s of compile recorded and said; the rows are those of a fresh program. A
    structure not run before (another n_steps) is compiled."""
    from sweep.compute.batch import BatchedProgram, forget_programs

    lowered = []
    real = BatchedProgram._lower
    monkeypatch.setattr(BatchedProgram, "_lower", lambda self, *a: lowered.append(1) or real(self, *a))
    path = write_study(STUDY)
    sweep.run(path, out=tmp_path / "a", chunk=8, progress=False)
    assert len(lowered) == 2, "two buckets (n_steps 400, 800), one program each"
    capsys.readouterr()
    other = write_study(STUDY.replace("x0_m = 0.5", "x0_m = 0.25"), "other")
    again = sweep.run(other, out=tmp_path / "b", chunk=8, progress=True)
    err = capsys.readouterr().err
    assert len(lowered) == 2, "the second run traced a program again"
    chunks = json.loads((tmp_path / "b" / "manifest.json").read_text())["chunks"]
    assert chunks and all(c["compile_s"] == 0.0 for c in chunks.values())
    assert "bucket 1/2: its program was compiled earlier in this process (compile 0 s)" in err
    assert "compiling bucket" not in err and "compile 0.0 s" in err
    forget_programs()
    fresh = sweep.run(other, out=tmp_path / "c", chunk=8, progress=False)
    assert len(lowered) == 4
    pd.testing.assert_frame_equal(again, fresh)
    sweep.run(write_study(STUDY.replace("n_steps = [400, 800]", "n_steps = [400, 600]"), "grown"),
              out=tmp_path / "d", chunk=8, progress=False)
    assert len(lowered) == 5, "n_steps = 600 is a new structure: compiled; 400 is reused"
