"""What the engine tells a user, on the oscillator: `sweep info MODEL`, the plan's warnings in `run`, one
line for a grow that `plan` and `run` agree on, the timings of a resumed run, progress off a terminal (no
escape codes), `<out>/run.log`, `sweep export --csv`, `--sort -METRIC`, and the oscillator's README."""
import io
import json
import re
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cli_run import cli
import store_faults
import sweep
from sweep.cli import join_dash_values

ROOT = Path(__file__).resolve().parents[1]
STUDY = """
model = "oscillator"
name = "says"
[fixed]
duration_s = 2.0
[grid]
omega_rad_s = [1.0, 2.0]
zeta = [0.0, 0.1, 0.5]
n_steps = [40, 50]
[output]
traces = 4
"""


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    d = tmp_path_factory.mktemp("says")
    (d / "says.toml").write_text(STUDY)
    sweep.run(d / "says.toml", out=d / "out", progress=False)
    return d / "out"


# ---- sweep info MODEL ----
@pytest.mark.parametrize("name", ["oscillator", "chatter"])
def test_info_lists_a_models_parameters_metrics_and_statuses(capsys, name):
    from sweep.report.model_info import bounds_text
    from sweep.registry import get_model

    model = get_model(name)
    rc, out, err = cli(capsys, "info", name)
    assert rc == 0, err
    lines = out.splitlines()
    for p in model.params:
        row = next((ln for ln in lines if ln.split()[:1] == [p.name]), None)
        assert row is not None, p.name
        cells = re.split(r"\s{2,}", row)
        assert cells[1] == p.unit and cells[3] == bounds_text(p) and cells[4] == ("static" if p.static else "traced")
    for m in model.metrics:
        assert any(ln.split()[:2] == [m.name, m.unit] for ln in lines), m.name
    statuses = next(ln for ln in lines if ln.startswith("statuses"))
    assert all(f"{v} ({k})" in statuses for k, v in model.status_codes.items())
    assert "diverged" in statuses
    rc, _, err = cli(capsys, "info", "no_such_model")
    assert rc == 2 and "model must be one of" in err and "Traceback" not in err


def test_bounds_read_as_intervals():
    from sweep.model import Param
    from sweep.report.model_info import bounds_text

    assert bounds_text(Param("a", "m", 1.0, low=0.0, high=5.0, low_open=True)) == "(0, 5]"
    assert bounds_text(Param("b", "-", 1, kind="int", low=1)) == "[1, inf)"
    assert bounds_text(Param("c", "-", "x", kind="str", choices=("x", "y"))) == "x | y"


# ---- --sort -METRIC ----
def test_sort_takes_a_metric_with_a_leading_minus(capsys, finished):
    assert join_dash_values(["show", "o", "--sort", "-x_m", "--top", "2"]) == ["show", "o", "--sort=-x_m", "--top", "2"]
    assert join_dash_values(["show", "o", "--sort", "x_m"]) == ["show", "o", "--sort", "x_m"]
    rc, out, err = cli(capsys, "show", finished, "--sort", "-energy_final_j_per_kg", "--top", "2")
    assert rc == 0, err
    assert "top 2 by energy_final_j_per_kg [J/kg] (largest first)" in out
    table = out.split("(largest first), status ok:\n")[1].splitlines()
    energies = [float(ln.split()[-2]) for ln in table[1:]]
    df = sweep.load(finished)
    assert energies == pytest.approx(sorted(df["energy_final_j_per_kg"], reverse=True)[:2], rel=1e-5)
    rc, out, err = cli(capsys, "report", finished, "--sort", "-x_final_m")
    assert rc == 0, err


# ---- the plan's warnings in run ----
def test_run_prints_the_warnings_plan_prints(capsys, write_study, tmp_path):
    path = write_study(STUDY.replace("n_steps = [40, 50]", "n_steps = [5, 6, 7, 8]"))
    rc, out, _ = cli(capsys, "plan", path, "--out", tmp_path / "o")
    assert rc == 0
    planned = [ln[len("warning   "):] for ln in out.splitlines() if ln.startswith("warning   ")]
    assert len(planned) == 2, out  # 4 static values, RK4's amplitude loss
    rc, _, err = cli(capsys, "run", path, "--out", tmp_path / "o", "--no-progress", "--no-report")
    assert rc == 0, err
    assert [ln[len("sweep: warning: "):] for ln in err.splitlines() if ln.startswith("sweep: warning: ")] == planned
    assert all(w in (tmp_path / "o" / "run.log").read_text() for w in planned)


# ---- growing: one line, plan and run agree ----
def _grow_line(text: str) -> str:
    return re.search(r"(\d[\d,]* rows kept \(same config_id\), \d[\d,]* rows no longer in the study set aside "
                     r"\(kept in the folder\), "
                     r"\d[\d,]* to compute)", text).group(1)


def test_a_grow_says_one_line_that_plan_and_run_agree_on(capsys, write_study, tmp_path):
    path = write_study(STUDY)
    out = tmp_path / "o"
    sweep.run(path, out=out, chunk=2, progress=False)
    capsys.readouterr()
    # zeta 0.5 leaves, 0.2 comes; traces for the first 8 rows: kept rows that now want traces the earlier run
    # did not record (omega 2, zeta 0) are computed again, not kept
    path.write_text(STUDY.replace("zeta = [0.0, 0.1, 0.5]", "zeta = [0.0, 0.1, 0.2]").replace("traces = 4",
                                                                                             "traces = 8"))
    rc, plan, err = cli(capsys, "plan", path, "--out", out)
    assert rc == 0, err
    rc, _, err = cli(capsys, "run", path, "--out", out, "--no-progress", "--no-report")
    assert rc == 0, err
    assert _grow_line(plan) == _grow_line(err)
    assert _grow_line(err) == "6 rows kept (same config_id), 4 rows no longer in the study set aside (kept in the " \
                              "folder), 6 to compute"
    assert re.search(r"sweep: 12 rows \(6 new, 6 resumed", err), err
    assert "aside     4 rows of the earlier run stay in the folder, out of this study's view (a study that names " \
           "them again shows them, no recompute): values no longer in the study: zeta = 0.5" in plan
    assert "Rows: row 4 (omega_rad_s=1, zeta=0.5, n_steps=40); row 5 (omega_rad_s=1, zeta=0.5, n_steps=50); " \
           "row 10 " in plan, plan
    assert "repaired" not in err, "a normal grow repairs nothing"
    assert err.count("rows kept") == 1
    # real damage in a grown folder is still said: a carried part truncated, then the study grows again
    m = json.loads((out / "manifest.json").read_text())
    carried = next(n for n, c in m["chunks"].items() if c.get("carried"))
    part = out / "metrics" / f"part-{carried}.parquet"
    part.write_bytes(part.read_bytes()[:100])
    path.write_text(path.read_text().replace("zeta = [0.0, 0.1, 0.2]", "zeta = [0.0, 0.1, 0.2, 0.3]"))
    rc, _, err = cli(capsys, "run", path, "--out", out, "--no-progress", "--no-report")
    assert rc == 0, err
    assert f"sweep: repaired {carried}: " in err and "its rows recomputed" in err
    fresh = write_study(path.read_text(), "fresh")
    pd.testing.assert_frame_equal(sweep.load(out), sweep.run(fresh, out=tmp_path / "f", progress=False))


# ---- timings of a resumed run ----
def test_the_timings_of_a_resumed_run_say_which_parts_are_earlier_runs(capsys, write_study, tmp_path,
                                                                       monkeypatch, fresh_programs):
    path = write_study(STUDY)
    out = tmp_path / "o"
    store_faults.install(monkeypatch.setattr, lambda p, n: (_ for _ in ()).throw(KeyboardInterrupt())
                        if (p, n) == ("renamed", "metrics/part-b001-c00000.parquet") else None)
    with pytest.raises(sweep.Interrupted):
        sweep.run(path, out=out, chunk=2, progress=False)
    store_faults.install(monkeypatch.setattr, None)
    sweep.run(path, out=out, chunk=2, progress=False)
    t = json.loads((out / "manifest.json").read_text())["timing"]
    saved = 12 - t["rows_new"]  # bucket 1, and the chunk renamed into place as the run stopped (adopted)
    assert saved == 8 and t["earlier"]["rows"] == saved and t["rows_resumed"] == saved
    assert t["earlier"]["compile_s"] > 0, "the earlier run compiled bucket 1"
    rc, text, _ = cli(capsys, "show", out)
    lines = [ln for ln in text.splitlines() if ln.startswith("timing") or ln.startswith("          earlier")]
    assert len(lines) == 2, text
    assert f"last run: {12 - saved} rows computed in wall" in lines[0]
    m = re.search(r"wall ([\d.]+) s = compile ([\d.]+) s \+ run ([\d.]+) s .*, (the rest ([\d.]+) s|compile and run "
                  r"overlap by ([\d.]+) s)", lines[0])
    wall, comp, run = (float(m.group(i)) for i in (1, 2, 3))
    rest = float(m.group(5)) if m.group(5) else -float(m.group(6))
    assert abs(wall - (comp + run + rest)) <= 0.15, "the parts add up to the wall time"
    assert f"earlier runs (1): {saved} rows" in lines[1] and "not in the wall time above" in lines[1]
    # a run of the complete study keeps them
    sweep.run(path, out=out, chunk=2, progress=False)
    assert json.loads((out / "manifest.json").read_text())["timing"] == t


# ---- progress off a terminal; run.log ----
ESCAPE = re.compile(r"\x1b\[|\r")


def test_progress_off_a_terminal_is_plain_lines(capsys, write_study, tmp_path, fresh_programs):
    sweep.run(write_study(STUDY), out=tmp_path / "o", chunk=2, progress=True)
    err = capsys.readouterr().err
    assert not ESCAPE.search(err), repr(err[:500])
    for line in ("sweep: bucket 1/2 n_steps=40: 6 of 6 rows to compute", "sweep: compiling bucket 2/2"):
        assert line in err
    assert re.search(r"sweep: 12/12 rows \(100%\), [\d,]+ cfg/s run time, ETA 0:00:00", err)
    log = (tmp_path / "o" / "run.log").read_text()
    assert not ESCAPE.search(log) and "sweep: bucket 2/2 n_steps=50: 6 of 6 rows to compute" in log


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_bars_on_a_terminal_stay_off_the_log(write_study, tmp_path, monkeypatch, fresh_programs):
    term = _Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    sweep.run(write_study(STUDY), out=tmp_path / "o", chunk=2, progress=True)
    assert "\r" in term.getvalue(), "bars drawn on the terminal"
    log = (tmp_path / "o" / "run.log").read_text()
    assert not ESCAPE.search(log)
    assert "sweep: compiling bucket 1/2" in log and re.search(r"sweep: 12/12 rows \(100%\)", log)
    assert re.search(r"^sweep: 12 rows \(12 new, 0 resumed, 0 not ok\) in ", log, re.M)


def test_every_run_appends_what_it_showed_to_run_log(capsys, write_study, tmp_path, monkeypatch):
    path = write_study(STUDY.replace("n_steps = [40, 50]", "n_steps = [5, 6, 7, 8]"))
    out = tmp_path / "o"
    rc, _, err = cli(capsys, "run", path, "--out", out, "--no-progress", "--no-report")
    assert rc == 0
    log = (out / "run.log").read_text()
    assert log.startswith(f"---- sweep run {path} --out {out} (fresh) at 20")
    assert log.split("\n", 1)[1] == err, "the log holds what the terminal showed"
    # a refused run (another study in the folder) writes nothing, to the log neither
    other = write_study(STUDY.replace('name = "says"', 'name = "other"'), "other")
    rc, _, err = cli(capsys, "run", other, "--out", out, "--no-progress")
    assert rc == 2 and "holds results of study 'says'" in err and (out / "run.log").read_text() == log
    # a stopped run logs the line it ended with; the resume appends under its own header
    path.write_text(path.read_text().replace("zeta = [0.0, 0.1, 0.5]", "zeta = [0.0, 0.1, 0.3]"))
    store_faults.install(monkeypatch.setattr, lambda p, n: (_ for _ in ()).throw(KeyboardInterrupt())
                        if (p, n) == ("renamed", "metrics/part-b000-c00000.parquet") else None)
    rc, _, err = cli(capsys, "run", path, "--out", out, "--no-progress", "--no-report")
    store_faults.install(monkeypatch.setattr, None)
    assert rc == 130, err
    log2 = (out / "run.log").read_text()
    assert log2.startswith(log) and "(grow) at 20" in log2
    assert log2.rstrip().endswith(err.strip().splitlines()[-1]) and "stopped by Ctrl-C" in log2.splitlines()[-1]
    assert type(sys.stderr).__name__ != "_Tee", "the capture ends with the command"
    rc, _, err = cli(capsys, "run", path, "--out", out, "--no-progress", "--no-report")
    assert rc == 0 and (out / "run.log").read_text().count("\n---- sweep run ") == 2


def test_a_run_from_python_writes_run_log_and_restores_the_streams(write_study, tmp_path):
    before = sys.stdout, sys.stderr
    sweep.run(write_study(STUDY), out=tmp_path / "o", progress=False)
    assert (sys.stdout, sys.stderr) == before
    assert "sweep: 12 rows (12 new" in (tmp_path / "o" / "run.log").read_text()


# ---- export ----
def test_export_csv_to_stdout_and_to_a_file(capsys, finished, tmp_path):
    rc, out, err = cli(capsys, "export", finished, "--csv")
    assert rc == 0, err
    df = sweep.load(finished)
    got = pd.read_csv(io.StringIO(out), dtype={"config_id": str})
    # every column that declares a unit is headed NAME [UNIT]; the README's line reads the names back
    units = df.attrs["units"]
    assert list(got.columns) == [f"{c} [{units[c]}]" if units.get(c) else c for c in df.columns], list(got.columns)
    assert "x_final_m [m]" in got.columns and "zeta [-]" in got.columns and "config_id" in got.columns
    got.columns = got.columns.str.replace(r" \[.*\]$", "", regex=True)
    assert list(got.columns) == list(df.columns) and len(got) == len(df)
    np.testing.assert_allclose(got["x_final_m"], df["x_final_m"], rtol=1e-12)
    assert list(got["config_id"]) == list(df["config_id"])
    rc, out, err = cli(capsys, "export", finished, "--csv", tmp_path / "m.csv", "--traces")
    assert rc == 0 and "rows of traces" in out and str(tmp_path / "m.csv") in out
    assert len(pd.read_csv(tmp_path / "m.csv")) == len(sweep.load_traces(finished))
    rc, _, err = cli(capsys, "export", finished, "--csv", finished / "x.csv")
    assert rc == 2 and "inside the run's folder" in err and not (finished / "x.csv").exists()
    rc, _, err = cli(capsys, "export", tmp_path / "nothing", "--csv")
    assert rc == 2 and "does not exist" in err


def test_export_writes_infinite_values_as_inf(tmp_path, capsys):
    from sweep.report.export import export_csv

    sweep.run({"model": "oscillator", "name": "grows", "fixed": {"duration_s": 2000.0, "n_steps": 2000},
               "grid": {"zeta": [-1.0, 0.1]}, "output": {"traces": False}}, out=tmp_path / "o", progress=False)
    export_csv(tmp_path / "o", tmp_path / "g.csv")
    df = sweep.load(tmp_path / "o")
    rows = [ln.split(",") for ln in (tmp_path / "g.csv").read_text().splitlines()]
    header, cells = rows[0], rows[1:]
    assert list(df["status"]) == ["diverged", "ok"]
    for name in ("x_final_m", "x_exact_m", "energy_final_j_per_kg"):
        v, cell = df[name].iat[0], cells[0][header.index(f"{name} [{df.attrs['units'][name]}]")]
        assert cell == ("" if np.isnan(v) else repr(float(v))), (name, v, cell)
    assert any(np.isinf(df[n].iat[0]) for n in ("x_final_m", "x_exact_m", "energy_final_j_per_kg"))


def test_units_travel_with_the_data_parquet_fields_dataframe_attrs(finished):
    """The unit of every parameter, metric and trace channel is in the parquet files' field metadata and in
    DataFrame.attrs["units"] of what the load API returns (the CSV header: the export test above)."""
    import pyarrow.parquet as pq

    from sweep.store.manifest import read_manifest

    man = read_manifest(finished)
    declared = {c["name"]: c["unit"] for role in ("params", "metrics", "traces") for c in man["columns"][role]}
    for kind in ("metrics", "traces"):
        part = sorted((finished / kind).glob("part-*.parquet"))[0]
        schema = pq.read_schema(part)
        got = {f.name: f.metadata[b"unit"].decode() for f in schema if f.metadata and b"unit" in f.metadata}
        assert got == {n: u for n, u in declared.items() if n in schema.names and u}, (kind, got)
    df, traces = sweep.load(finished), sweep.load_traces(finished)
    assert df.attrs["units"]["x_final_m"] == "m" and df.attrs["units"]["omega_rad_s"] == "rad/s"
    assert df.attrs["units"] == {n: u for n, u in declared.items() if n in df}
    assert traces.attrs["units"] == {n: u for n, u in declared.items() if n in traces} and "t_s" in traces.attrs["units"]


def test_the_oscillators_rk4_warning_gives_the_amplitude_the_run_loses():
    """The loss is 1 - |R(i h)|^n (a fraction below 100 %; the small-step series n h^6 / 144 said 888.9 % at
    h = 2, 20 steps), the same as the RK4 rollout's own amplitude after n steps."""
    import jax.numpy as jnp

    from models.oscillator import MODEL, _rk4_rollout

    table = pd.DataFrame({"omega_rad_s": [2.0, 2.0], "duration_s": [20.0, 1.0], "n_steps": [20, 200],
                          "zeta": 0.0, "x0_m": 1.0})
    (text,) = MODEL.plan_warnings(table)
    lost = float(re.search(r"RK4 loses about (\d+\.\d)% of the amplitude", text).group(1))
    (x, v), _ = _rk4_rollout(jnp.float32(2.0), jnp.float32(0.0), jnp.float32(1.0), jnp.float32(20.0), 20)
    amplitude = float(np.hypot(x, v / 2.0))  # of x0 = 1: sqrt(x^2 + (v / omega)^2)
    assert lost == round(100 * (1 - amplitude), 1) and lost < 100, text
    assert f"{amplitude:.3g} of it is left" in text, text


@pytest.mark.parametrize("name", ["smoke", "chatter_smoke", "lobes_smoke", "oscillator_demo"])
def test_the_shipped_smoke_studies_warn_of_nothing_in_their_own_settings(name):
    """A warning on every run of a shipped study teaches a user to skip warnings (the smoke study's final
    window was its whole run, and its bridle time constant below the 2 dt_s MuJoCo clamps it to)."""
    from sweep.execute.plan import plan_study

    assert plan_study(Path(__file__).resolve().parents[1] / "studies" / f"{name}.toml")["warnings"] == []


# ---- the oscillator's README ----
def test_the_oscillator_readme_describes_every_parameter_and_output():
    from sweep.registry import get_model

    model = get_model("oscillator")
    text = (ROOT / "models" / "oscillator" / "README.md").read_text()
    for p in model.params:
        row = next(ln for ln in text.splitlines() if ln.startswith(f"| `{p.name}` |"))
        assert f"| {p.unit} |" in row and ("static" if p.static else "traced") in row, p.name
    for m in (*model.metrics, *model.traces):
        assert f"`{m.name}`" in text, m.name
    assert all(label in text for label in model.status_codes.values())
    assert "## Validation (measured)" in text and "## Physics" in text
