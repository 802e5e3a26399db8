"""The user's loop on the oscillator: overrides, plan / dry-run, progress, show / ls / compare, growing a
study, Ctrl-C and SIGTERM, the HTML report (in a real headless browser where Chromium is installed)."""
import json
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cli_run import cli
import store_faults
import sweep
from browser import browser_flags, chromium, render_dom
from sweep.cli import main

ROOT = Path(__file__).resolve().parents[1]
STUDY = """
model = "oscillator"
name = "loop"
description = "loop test"
[fixed]
duration_s = 2.0
x0_m = 1.0
[grid]
omega_rad_s = [1.0, 2.0]
zeta = [0.0, 0.1, 0.5]
n_steps = [40, 50]
[output]
traces = 4
"""


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """One CLI run (with its report) shared by the read-only tests."""
    d = tmp_path_factory.mktemp("loop")
    (d / "loop.toml").write_text('figures = "response"\n' + STUDY)
    assert main(["run", str(d / "loop.toml"), "--out", str(d / "out"), "--no-progress"]) == 0
    return d


# ---- 2. overrides ----
def test_overrides_from_the_command_line_and_python(capsys, write_study, tmp_path):
    path = write_study(STUDY)
    rc, _, err = cli(capsys, "run", path, "grid.zeta=0.2,0.3", "--out", tmp_path / "o", "fixed.duration_s=1.5",
                     "~grid.omega_rad_s", "fixed.tag=variant", "--no-progress", "--no-report")
    assert rc == 0, err
    df = sweep.load(tmp_path / "o")
    assert sorted(df["zeta"].unique()) == [0.2, 0.3] and set(df["duration_s"]) == {1.5}
    assert set(df["omega_rad_s"]) == {2.0} and set(df["tag"]) == {"variant"} and len(df) == 4
    m = json.loads((tmp_path / "o" / "manifest.json").read_text())
    assert m["study"]["overrides"] == ["grid.zeta=0.2,0.3", "fixed.duration_s=1.5", "~grid.omega_rad_s",
                                       "fixed.tag=variant"]
    assert m["study"]["effective"]["grid"] == {"zeta": [0.2, 0.3], "n_steps": [40, 50]}
    # the same from Python, from a dict and from a Study: the same table
    study = sweep.as_study(path, ["grid.zeta=0.2,0.3", "fixed.duration_s=1.5", "~grid.omega_rad_s",
                                  "fixed.tag=variant"])
    a = sweep.run(study, out=tmp_path / "a", progress=False)
    raw = {"model": "oscillator", "name": "loop", "fixed": {"duration_s": 2.0, "tag": "variant"},
           "grid": {"zeta": [0.1], "n_steps": [40, 50]}}
    b = sweep.run(raw, out=tmp_path / "b", overrides=["grid.zeta=[0.2, 0.3]", "fixed.duration_s=1.5",
                                                       "fixed.omega_rad_s=2.0"], progress=False)
    cols = ["config_id", "x_final_m"]
    pd.testing.assert_frame_equal(a[cols], df[cols])
    pd.testing.assert_frame_equal(b[cols], df[cols])
    # a parameter moved from [fixed] to [grid] by an override
    c = sweep.run(raw, out=tmp_path / "c", overrides=["grid.duration_s=1,2"], progress=False)
    assert sorted(c["duration_s"].unique()) == [1.0, 2.0]


@pytest.mark.parametrize("override, must", [
    ("grid.zetta=0.1", ["zetta", "did you mean 'zeta'"]),
    ("fixed.duration_s=abc", ["duration_s = 'abc'", "a number in (0.0, 10000.0]"]),
    ("grid.zeta=0.1,0.1", ["zeta lists 0.1 twice"]),
    ("duration_s", ["override 'duration_s' must be section.key=value"]),
    ("grdi.zeta=1", ["'grdi.zeta' must be a top-level key or one of"]),
    ("~fixed.nothing", ["the study has no 'fixed.nothing' to remove"]),
    ("sample.n=0", ["[sample]: n = 0 must be an integer >= 1"]),
])
def test_bad_overrides_are_one_paragraph_errors(capsys, write_study, tmp_path, override, must):
    rc, _, err = cli(capsys, "run", write_study(STUDY), override, "--out", tmp_path / "o", "--no-progress")
    assert rc == 2 and err.startswith("Error:") and "Traceback" not in err and err.count("\n") == 1, err
    for m in must:
        assert m in err, (m, err)
    assert not (tmp_path / "o").exists()


# ---- 3. plan ----
def test_plan_and_dry_run_compute_and_write_nothing(capsys, write_study, tmp_path):
    path = write_study(STUDY)
    out = tmp_path / "o"
    rc, text, err = cli(capsys, "plan", path, "--out", out)
    assert rc == 0, err
    assert "rows      12 (4 with traces) in 2 buckets" in text
    assert re.search(r"\n\s+1\s+6\s+8\s+1\s+[\d.]+ MiB\s+(yes|no)\s+n_steps=40", text), text
    assert "structure tag=a" in text and "warnings  none" in text and "a fresh run" in text
    assert not out.exists()
    rc, text2, _ = cli(capsys, "run", path, "--out", out, "--dry-run")
    same = lambda t: [x for x in t.splitlines() if not x.startswith("device")]  # noqa: E731 (free memory varies)
    assert rc == 0 and same(text2) == same(text) and not out.exists()
    assert cli(capsys, "run", path, "--out", out, "--no-progress", "--no-report")[0] == 0
    rc, text, _ = cli(capsys, "plan", path, "--out", out, "grid.zeta=0.0,0.1,0.5,0.9")
    assert "the study changed: 12 rows kept" in text
    # the buckets of the rows the grow computes (zeta 0.9: 2 rows a bucket), at the chunk size the run uses:
    # the one the earlier run compiled for this structure (8), not one chosen for 2 rows (no new compile)
    assert re.search(r"\n\s+1\s+2\s+8\s+1\s+[\d.]+ MiB\s+(yes|no)\s+n_steps=40", text), text


def test_plan_warns_of_traps(capsys, write_study):
    text = STUDY.replace("n_steps = [40, 50]", "n_steps = [4, 5, 6, 7]") + \
        "[sample]\nn = 3\n[sample.ranges]\nx0_m = [0.001, 10.0]\n"
    text = text.replace("x0_m = 1.0\n", "")
    rc, out, err = cli(capsys, "plan", write_study(text))
    assert rc == 0, err
    assert "warning   n_steps is a static (structural) parameter: its 4 values make 4 buckets" in out
    assert "warning   [sample.ranges] x0_m = [0.001, 10] spans 4 decades on a linear scale" in out
    assert re.search(r"warning   \d+ rows have omega_rad_s·duration_s/n_steps up to 1\.00: RK4 loses about "
                     r"\d+\.\d% of the amplitude", out), out


# ---- 1. progress, clean output ----
def test_progress_prints_the_structure_once_and_labels_buckets_by_what_differs(write_study, tmp_path, capsys,
                                                                           fresh_programs):
    sweep.run(write_study(STUDY), out=tmp_path / "o", progress=True)
    err = capsys.readouterr().err
    assert err.count("shared structure: tag=a") == 1
    assert "sweep: 12 rows in 2 buckets (2 to run, one compiled program each); shared structure: tag=a; " \
           "buckets differ in n_steps" in err
    assert "bucket 1/2 n_steps=40" in err and "bucket 2/2 n_steps=50" in err
    assert "compiling bucket 1/2" in err and "cfg/s run time, ETA" in err
    assert "tag=a" not in err.split("buckets differ in n_steps")[1], "static values repeated in bar labels"


def test_bucket_labels_of_many_static_parameters_stay_short():
    from sweep.compute.buckets import Bucket
    from sweep.execute.progress import bucket_label, differing_static, shared_static

    common = {f"p{i}": i * 1.5 for i in range(25)}
    bs = [Bucket(i, {**common, "n_links": n}, np.arange(3)) for i, n in enumerate((3, 8))]
    assert differing_static(bs) == ["n_links"] and bucket_label(bs[1], ["n_links"]) == "n_links=8"
    assert len(shared_static(bs)) > 100 and "n_links" not in shared_static(bs)
    long = [Bucket(i, {f"k{j}": f"{i}-{'x' * 30}" for j in range(9)}, np.arange(2)) for i in range(2)]
    assert len(bucket_label(long[0], differing_static(long))) <= 60


def test_third_party_import_notices_are_filtered():
    from sweep.input.study import quiet_import

    def noisy():
        print("Failed to import warp: No module named 'warp'")
        print("Failed to import mujoco_warp: No module named 'warp'")
        print("a real message")
        return 7

    import contextlib
    import io
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert quiet_import(noisy) == 7
    assert buf.getvalue() == "a real message\n"


# ---- 5. show, ls, compare ----
def test_show_is_a_summary_a_person_reads(capsys, finished):
    rc, text, err = cli(capsys, "show", finished / "out")
    assert rc == 0, err
    assert "swept     omega_rad_s [rad/s]: 1, 2; zeta: 0, 0.1, 0.5; n_steps: 40, 50" in text
    assert "status    ok 12" in text and "non-finite none" in text and "state     finished" in text
    assert re.search(r"x_final_m\s+m\s", text), text
    rc, text, _ = cli(capsys, "show", finished / "out", "--sort=-x_min_m", "--top", "3")
    assert "top 3 by x_min_m [m] (largest first), status ok:" in text
    listed = text.split("status ok:\n")[1].splitlines()
    assert len(listed) == 4 and listed[0].split() == ["omega_rad_s", "zeta", "n_steps", "x_min_m", "status"]
    df = sweep.load(finished / "out")
    assert float(listed[1].split()[3]) == pytest.approx(df["x_min_m"].max(), rel=1e-5)
    rc, text, _ = cli(capsys, "show", finished / "out", "--columns", "row,zeta", "--top", "2")
    assert text.splitlines()[-3].split() == ["row", "zeta"] and len(text.split("non-finite none")[1].splitlines()) == 4
    rc, _, err = cli(capsys, "show", finished / "out", "--sort", "nosuch")
    assert rc == 2 and "--sort 'nosuch': not a column" in err


def test_ls_and_compare(capsys, finished, tmp_path):
    shutil.copytree(finished / "out", tmp_path / "results" / "a")
    sweep.run(finished / "loop.toml", out=tmp_path / "results" / "b", overrides=["fixed.x0_m=2.0"],
              progress=False)
    sweep.run(finished / "loop.toml", out=tmp_path / "results" / "c", overrides=["grid.zeta=0.0,0.1,0.5,0.9"],
              progress=False)
    (tmp_path / "results" / "notes").mkdir()
    rc, text, _ = cli(capsys, "ls", tmp_path / "results")
    lines = text.splitlines()
    assert rc == 0 and [line.split()[0] for line in lines[1:]] == ["a", "b", "c"]
    assert all("finished" in line and "oscillator" in line for line in lines[1:])
    assert "12/12" in lines[1] and "16/16" in lines[3]
    rc, text, _ = cli(capsys, "compare", tmp_path / "results" / "a", tmp_path / "results" / "c")
    assert "shared configurations (same config_id): 12; only in a: 0; only in b: 4" in text
    assert re.search(r"x_final_m\s+m\s+0\s+0\s+0\s+0", text), text
    rc, text, _ = cli(capsys, "compare", tmp_path / "results" / "a", tmp_path / "results" / "b")
    assert "shared configurations (same config_id): 0" in text


# ---- 6. grow a study ----
def test_a_grown_study_keeps_every_unchanged_row_and_computes_only_the_new_ones(write_study, tmp_path, capsys,
                                                                                monkeypatch):
    path = write_study(STUDY)
    out = tmp_path / "o"
    sweep.run(path, out=out, chunk=2, progress=False)
    capsys.readouterr()
    grown_text = STUDY.replace("zeta = [0.0, 0.1, 0.5]", "zeta = [0.0, 0.05, 0.1, 0.5]")
    path.write_text(grown_text)
    # a kill in the middle of the first grown run, then the resume: the same as one uninterrupted grow
    store_faults.install(monkeypatch.setattr, lambda p, n: (_ for _ in ()).throw(KeyboardInterrupt())
                        if (p, n) == ("renamed", "metrics/part-b000-c00000.parquet") else None)
    with pytest.raises(sweep.Interrupted):
        sweep.run(path, out=out, progress=False)
    store_faults.install(monkeypatch.setattr, None)
    err = capsys.readouterr().err
    assert "12 rows kept (same config_id), 0 rows no longer in the study set aside (kept in the folder), " \
           "4 to compute" in err
    grown = sweep.run(path, out=out, progress=False)
    err = capsys.readouterr().err
    assert "2 new, 14 resumed" in err, err
    fresh_path = write_study(grown_text, "fresh")
    fresh = sweep.run(fresh_path, out=tmp_path / "fresh", progress=False)
    pd.testing.assert_frame_equal(grown, fresh)
    pd.testing.assert_frame_equal(sweep.load_traces(out), sweep.load_traces(tmp_path / "fresh"))
    m = json.loads((out / "manifest.json").read_text())
    assert len(m["study_versions"]) == 2 and m["carried"]["rows"] == 12
    assert [r["mode"] for r in m["runs"]] == ["fresh", "grow", "resume"]
    # shrink it: the rows set aside are said and stay in the folder, out of the view
    path.write_text(STUDY.replace("zeta = [0.0, 0.1, 0.5]", "zeta = [0.1]").replace("traces = 4", "traces = 0"))
    small = sweep.run(path, out=out, progress=False)
    assert "4 rows kept (same config_id), 12 rows no longer in the study set aside (kept in the folder), " \
           "0 to compute" in capsys.readouterr().err
    assert len(sweep.load(out, kept=True)) == 12 and sweep.load(out).attrs["kept_rows"] == 12
    pd.testing.assert_frame_equal(small.drop(columns="row"),
                                  fresh[fresh["zeta"] == 0.1].reset_index(drop=True).drop(columns="row"))
    assert list(small["row"]) == [0, 1, 2, 3]


# ---- 7. signals ----
SLOW = STUDY.replace("[40, 50]", "[100000]").replace("zeta = [0.0, 0.1, 0.5]",
                                                     "zeta = [" + ", ".join(f"{0.01 * i:.2f}" for i in range(20)) + "]")


def chunks_done(out: Path) -> int:
    """Chunks the manifest records as done (written atomically: a reader sees the old one or the new one).
    Not the part files: a chunk's metrics part is renamed into place before the manifest records the chunk
    (its write and fsync), so a signal sent on seeing two metrics parts can land in between, and the run then
    rightly says that one chunk (2 rows) is saved (the next run adopts the other's parts). On a loaded machine
    (two test workers on two cores) that window is hit often enough to fail the test now and then."""
    try:
        chunks = json.loads((out / "manifest.json").read_text())["chunks"]
    except (OSError, ValueError, KeyError):
        return 0
    return sum(c.get("state") == "done" for c in chunks.values())


@pytest.mark.parametrize("sig, code, word", [(signal.SIGINT, 130, "Ctrl-C"), (signal.SIGTERM, 143, "SIGTERM")])
def test_ctrl_c_and_sigterm_end_with_one_line_and_nothing_lost(write_study, tmp_path, sig, code, word):
    path, out = write_study(SLOW), tmp_path / "o"
    p = subprocess.Popen([sys.executable, "-m", "sweep.cli", "run", str(path), "--out", str(out), "--chunk", "2",
                          "--no-progress", "--no-report"], cwd=ROOT, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 240
    while time.time() < deadline and chunks_done(out) < 2:
        time.sleep(0.05)
    p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    assert p.returncode == code, err
    assert "Traceback" not in err and err.strip().count("\n") == 0, err
    m = re.search(rf"sweep: stopped by {word}; (\d+) of 40 rows are saved in .*; rerun the same command to "
                  rf"resume", err)
    assert m, err
    assert len(sweep.load(out)) == int(m.group(1)) >= 4
    assert sweep.run(path, out=out, progress=False, figures=False)["row"].tolist() == list(range(40))


# ---- 4. the report (its figures: tests/test_report.py, tests/test_report_nonfinite.py) ----
def test_report_renders_in_a_headless_browser(finished, tmp_path):
    browser = chromium()
    if browser is None:
        pytest.skip("no Chromium on this machine (Debian: apt-get install chromium); the HTML is tested above")
    page = finished / "out" / "report.html"
    assert page.is_file(), "sweep run writes the report"
    text = page.read_text()
    # self-contained: the page's markup loads nothing from elsewhere (plotly.js is inlined; the links inside
    # its text are its own constants), and it renders below with every host unresolvable
    markup = re.sub(r"<script[^>]*>.*?</script>", "", text, flags=re.S)
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:|//)""", markup), "self-contained: no network"
    assert "<script src" not in text and "<link " not in markup
    n_plots, n_img = len(re.findall(r"<section class='view' data-view=", text)), text.count("<img ")
    assert (n_plots, n_img) == (1, 1)  # one figure view (a metric selector) and the model's figure of the study
    flags = browser_flags(tmp_path / "profile")
    dom = render_dom(page, tmp_path / "profile")
    assert f'data-figures-rendered="{n_plots + n_img}/{n_plots + n_img}"' in dom, dom[-500:]
    assert dom.count('class="main-svg"') >= n_plots, "plotly.js drew every plot"
    # the oscillator declares no better value of any metric: the page says so instead of a best-rows table
    for table in ("swept", "status", "headline", "no-best", "provenance"):
        assert f'id="{table}"' in dom or f"id='{table}'" in dom
    shot = tmp_path / "report.png"
    subprocess.run(flags + ["--window-size=1280,2400", "--virtual-time-budget=10000", f"--screenshot={shot}",
                            page.as_uri()], capture_output=True, timeout=120)
    assert shot.stat().st_size > 50_000
