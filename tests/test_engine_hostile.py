"""Hostile input: every probe of the reliability review gets a one-paragraph error with exit 2 (or a
repair), no traceback, nothing written outside the output folder, nothing imported or executed from a
study, and nothing lost."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

import sweep
from sweep.cli import main

ROOT = Path(__file__).resolve().parents[1]
BASE = 'model = "oscillator"\n[fixed]\nduration_s = 1.0\nn_steps = 20\n[grid]\nzeta = [0.1, 0.2]\n'


def cli(capsys, *args):
    rc = main([str(a) for a in args])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def assert_one_paragraph(rc, err, *must):
    assert rc == 2, err
    assert err.startswith("Error:") and "Traceback" not in err and err.count("\n") == 1, err
    for m in must:
        assert m in err, (m, err)


def test_figures_come_only_from_the_models_registry(capsys, write_study, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    marker = tmp_path / "payload-ran"
    (tmp_path / "payload.py").write_text(f"open({str(marker)!r}, 'w').write('x')\ndef f(*a): pass\n")
    for spec in ("os:system", "builtins:print", "payload", "payload:f", "sweep_models.oscillator.figures:response"):
        study = write_study(f'figures = "{spec}"\n' + BASE)
        rc, _, err = cli(capsys, "run", study, "--out", tmp_path / "o", "--no-progress")
        assert_one_paragraph(rc, err, f"figures = {spec!r} is not a figure of model 'oscillator'",
                             "its figures are ['response']")
    assert not marker.exists() and "payload" not in sys.modules
    assert not (tmp_path / "o").exists(), "checked before any compute or write"
    rc, _, err = cli(capsys, "run", write_study('figures = ["response"]\n' + BASE), "--out", tmp_path / "o",
                     "--no-progress")
    assert rc == 0 and (tmp_path / "o" / "figures" / "response.png").stat().st_size > 5000, err
    assert json.loads((tmp_path / "o" / "manifest.json").read_text())["figures"] == ["response.png"]


@pytest.mark.parametrize("name, must", [
    ("../../escape", "name = '../../escape' is not a plain file name"),
    ("/abs/escape", "is not a plain file name"),
    ("a" * 300, "is not a plain file name"),
    ("a\\u0000b", "is not a plain file name"),
    ("..", "is not a plain file name"),
    ("", "is not a plain file name"),
])
def test_a_study_name_is_a_plain_file_name(capsys, write_study, tmp_path, monkeypatch, name, must):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "work").mkdir()
    monkeypatch.chdir(tmp_path / "work")
    study = write_study(f'name = "{name}"\n' + BASE)
    tune_study = write_study(f'name = "{name}"\n' + BASE.split("[grid]")[0] + '[tune]\n'
                             'target = { zeta = 0.3 }\n[tune.params]\nzeta = { init = 0.2, low = 0.01, high = 2.0 }\n',
                             "t")
    for cmd, path in (("run", study), ("tune", tune_study)):
        rc, _, err = cli(capsys, cmd, path, "--no-progress")
        assert_one_paragraph(rc, err, must, "use --out for another place")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml", "t.toml", "work"]
    assert not any((tmp_path / "work").iterdir())


def test_default_name_from_an_unusable_file_name_is_refused(capsys, tmp_path):
    bad = tmp_path / "-dash.toml"
    bad.write_text(BASE)
    rc, _, err = cli(capsys, "run", bad, "--no-progress")
    assert_one_paragraph(rc, err, "cannot be used as the study name", 'set name = "..."')


def test_force_deletes_only_what_the_engine_wrote(capsys, write_study, tmp_path):
    study = write_study('figures = "response"\n' + BASE)
    foreign = tmp_path / "target"
    (foreign / "figures").mkdir(parents=True)
    (foreign / "figures" / "mine.png").write_bytes(b"keep")
    rc, _, err = cli(capsys, "run", study, "--out", foreign, "--force", "--no-progress")
    assert_one_paragraph(rc, err, "not a sweep output", "never deletes what it did not write")
    assert (foreign / "figures" / "mine.png").read_bytes() == b"keep"
    out = tmp_path / "out"
    assert cli(capsys, "run", study, "--out", out, "--no-progress")[0] == 0
    (out / "figures" / "mine.png").write_bytes(b"keep")
    (out / "notes.txt").write_text("keep")
    rc, _, err = cli(capsys, "run", study, "--out", out, "--force", "--no-progress")
    assert rc == 0 and "--force: removed 4 files of the earlier run" in err, err  # part, figure, report, manifest
    assert (out / "figures" / "mine.png").read_bytes() == b"keep" and (out / "notes.txt").read_text() == "keep"
    assert (out / "figures" / "response.png").exists()


@pytest.mark.parametrize("text, must", [
    ('model = "oscillator"\nx = ' + "[" * 1000 + "]" * 1000 + "\n", ["nested too deeply"]),
    ('model = "oscillator"\nx = ' + "[" * 40 + "]" * 40 + "\n", ["nested more than 16 deep"]),
    ('model = "oscillator"\n[grid]\ntag = ["' + "x" * 1_000_000 + '", "b"]\n', ["tag", "at most 256 characters"]),
    ('model = "oscillator"\n[fixed]\ntag = "a\\u0000b"\n', ["tag", "without NUL"]),
    ('model = "oscillator"\n[grid]\nzeta = [0.1, 0.2, 0.1]\n', ["zeta lists 0.1 twice", "positions 1 and 3"]),
    ('model = "oscillator"\n[[cases]]\nzeta = 0.2\n[[cases]]\nzeta = 0.2\n', ["rows 0 and 1 are the same configuration"]),
    ('model = "oscillator"\n[[cases]]\nzeta = 0.1\n[[cases]]\nx0_m = 1.0\n',
     ["rows 0 and 1 are the same configuration", "defaults apply"]),
    ('model = "oscillator"\n[sample]\nn = 8\n[sample.ranges]\nn_steps = [10, 11]\n',
     ["the same configuration", "[sample] drew it twice"]),
    ('model = "oscillator"\nfigures = 3\n', ["figures = '3' must be a figure name"]),
    ('model = "oscillator"\ndescription = 5\n', ["description must be a string"]),
])
def test_hostile_study_text(capsys, write_study, tmp_path, text, must):
    rc, _, err = cli(capsys, "run", write_study(text), "--out", tmp_path / "o", "--no-progress")
    assert_one_paragraph(rc, err, *must)
    assert len(err) < 2000, "the error does not echo the input"
    assert not (tmp_path / "o").exists()


def test_study_file_size_limit(capsys, tmp_path):
    p = tmp_path / "big.toml"
    p.write_text(BASE + "# " + "x" * (1 << 20) + "\n")
    rc, _, err = cli(capsys, "run", p, "--no-progress")
    assert_one_paragraph(rc, err, "a study is at most 1,048,576 bytes")


@pytest.mark.parametrize("out, must", [
    ("a" * 300, "file systems allow 255 bytes per name"),
    ("bad\x00name", "contains a NUL character"),
])
def test_hostile_output_paths(capsys, write_study, tmp_path, out, must):
    rc, _, err = cli(capsys, "run", write_study(BASE), "--out", str(tmp_path) + "/" + out, "--no-progress")
    assert_one_paragraph(rc, err, must)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]


def test_changed_model_code_or_packages_refuse_a_resume(capsys, write_study, tmp_path):
    """The manifest's fingerprint stands for the code that computed the rows; another one refuses the
    resume (the probe: kill, edit the model, resume, got 339 old + 21 new rows)."""
    study = write_study(BASE)
    out = tmp_path / "o"
    assert cli(capsys, "run", study, "--out", out, "--chunk", "1", "--no-progress")[0] == 0
    m = json.loads((out / "manifest.json").read_text())
    m["fingerprint"]["model_code_sha256"] = "0" * 64
    m["fingerprint"]["versions"]["jax"] = "0.4.0"
    (out / "manifest.json").write_text(json.dumps(m))
    rc, _, err = cli(capsys, "run", study, "--out", out, "--no-progress")
    assert_one_paragraph(rc, err, "rows computed under other code or packages", "the code of model 'oscillator'",
                         "jax 0.4.0 then, 0.7.0 now", "--force", "--allow-changed-code")
    rc, _, err = cli(capsys, "run", study, "--out", out, "--no-progress", "--allow-changed-code")
    assert rc == 0, err
    runs = json.loads((out / "manifest.json").read_text())["runs"]
    assert len(runs) == 2 and runs[0]["fingerprint"]["model_code_sha256"] != "0" * 64


@pytest.mark.parametrize("scheme", [None, 1, "2"])
def test_a_folder_of_another_config_id_scheme_is_refused_before_any_compute(capsys, write_study, tmp_path, scheme):
    """Ids of another scheme cannot be matched to this table's: resuming, growing, planning into the folder
    or comparing with it is refused (with no scheme recorded: ids of the earlier sha256 scheme)."""
    study = write_study(BASE)
    out = tmp_path / "o"
    assert cli(capsys, "run", study, "--out", out, "--no-progress", "--no-report")[0] == 0
    m = json.loads((out / "manifest.json").read_text())
    assert m["config_id_scheme"] == 2
    if scheme is None:
        del m["config_id_scheme"]
    else:
        m["config_id_scheme"] = scheme
    (out / "manifest.json").write_text(json.dumps(m))
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*")}
    grown = write_study('name = "s"\n' + BASE.replace("[0.1, 0.2]", "[0.1, 0.2, 0.3]"), name="g")
    for args in ([study], [study, "--resume"], [study, "--allow-changed-code"], [grown]):
        rc, _, err = cli(capsys, "run", *args, "--out", out, "--no-progress")
        assert_one_paragraph(rc, err, "written by an engine with another config_id scheme",
                             "no scheme recorded" if scheme is None else f"scheme {scheme!r}", "--force", "--out")
    rc, _, err = cli(capsys, "plan", study, "--out", out)
    assert_one_paragraph(rc, err, "another config_id scheme")
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*")} == before  # nothing computed or written
    other = tmp_path / "new"
    assert cli(capsys, "run", study, "--out", other, "--no-progress", "--no-report")[0] == 0
    rc, _, err = cli(capsys, "compare", out, other)
    assert_one_paragraph(rc, err, "other config_id schemes", "cannot be matched")
    rc, _, err = cli(capsys, "run", study, "--out", out, "--no-progress", "--force", "--no-report")
    assert rc == 0, err
    assert json.loads((out / "manifest.json").read_text())["config_id_scheme"] == 2


def test_the_fingerprint_follows_the_models_source(tmp_path, monkeypatch):
    import importlib

    from sweep.provenance import code_fingerprint, differences

    pkg = tmp_path / "fpmodels" / "toy"
    pkg.mkdir(parents=True)
    (tmp_path / "fpmodels" / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("from sweep.model import ModelBase\nclass Toy(ModelBase):\n    name = 'toy'\n"
                                     "MODEL = Toy()\n")
    (pkg / "util.py").write_text("K = 1.0\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    model = importlib.import_module("fpmodels.toy").MODEL
    before = code_fingerprint(model)
    assert before["model_files"] == 2  # __init__, util (sweep/model.py is in the engine's hash)
    (pkg / "util.py").write_text("K = 2.0\n")
    after = code_fingerprint(model)
    assert differences(before, after) and "the code of model 'toy'" in differences(before, after)[0]
    assert differences(after, code_fingerprint(model)) == []


def test_tune_target_file_content_is_never_echoed(capsys, write_study, tmp_path):
    secret = tmp_path / "elsewhere" / "secret.csv"
    secret.parent.mkdir()
    secret.write_text("SECRET_TOKEN_123,other\n1,2\n")
    text = BASE.split("[grid]")[0] + '[tune]\nchannels = ["x_m"]\ntarget = "TARGET"\n' \
        '[tune.params]\nzeta = { init = 0.2, low = 0.01, high = 2.0 }\n'
    for target, must in ((str(secret), "lacks the columns ['t_s', 'x_m'] (it has 2 columns)"),
                         ("/etc/passwd", "must be a .csv or .parquet or .pq file"),
                         ("/etc/hostname.csv", "file not found")):
        rc, _, err = cli(capsys, "tune", write_study(text.replace("TARGET", target)), "--out", tmp_path / "o",
                         "--no-progress")
        assert_one_paragraph(rc, err, must)
        assert "SECRET" not in err and "root:" not in err
    assert not (tmp_path / "o").exists()


def test_show_of_a_damaged_or_missing_folder_and_load_of_a_typo(capsys, write_study, tmp_path):
    assert cli(capsys, "run", write_study(BASE), "--out", tmp_path / "results" / "smoke", "--no-progress")[0] == 0
    rc, _, err = cli(capsys, "show", tmp_path / "results" / "smok")
    assert_one_paragraph(rc, err, "does not exist", f"did you mean {str(tmp_path / 'results' / 'smoke')!r}")
    with pytest.raises(sweep.InputError, match="did you mean"):
        sweep.load(tmp_path / "results" / "smok")
    (tmp_path / "results" / "other").mkdir()
    rc, _, err = cli(capsys, "show", tmp_path / "results" / "other")
    assert_one_paragraph(rc, err, "holds no manifest.json: not a sweep output directory")


def test_show_into_a_closed_pipe_is_quiet(write_study, tmp_path):
    out = tmp_path / "o"
    sweep.run(write_study(BASE), out=out, progress=False)
    r, w = os.pipe()
    os.close(r)  # the reader (`head`) has gone before show prints
    p = subprocess.run([sys.executable, "-m", "sweep.cli", "show", str(out)], cwd=ROOT, stdout=w,
                       stderr=subprocess.PIPE, text=True, timeout=120)
    os.close(w)
    assert p.returncode == 0 and p.stderr == "", p.stderr


def test_a_finished_table_is_unchanged_by_every_refused_probe(capsys, write_study, tmp_path):
    """After all the refusals above on one folder, its table is the one first written."""
    study = write_study(BASE)
    out = tmp_path / "o"
    first = sweep.run(study, out=out, progress=False)
    for text in (BASE.replace("0.2]", "0.3]"), 'figures = "os:system"\n' + BASE, 'name = "../x"\n' + BASE):
        rc, _, err = cli(capsys, "run", write_study(text, "probe"), "--out", out, "--no-progress")
        assert rc == 2, err
    pd.testing.assert_frame_equal(sweep.load(out), first)
