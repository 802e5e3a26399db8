"""Hostile input: every probe of the reliability review gets a one-paragraph error with exit 2 (or a
repair), no traceback, nothing written outside the output folder, nothing imported or executed from a
study, and nothing lost."""
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import jax
import pandas as pd
import pytest

from cli_run import cli
import sweep

ROOT = Path(__file__).resolve().parents[1]
BASE = 'model = "oscillator"\n[fixed]\nduration_s = 1.0\nn_steps = 20\n[grid]\nzeta = [0.1, 0.2]\n'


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
    # part, figure, report; the manifest stays until the new run's replaces it
    assert rc == 0 and "--force: deleted 3 files of the earlier run" in err, err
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
                         f"jax 0.4.0 then, {jax.__version__} now", "--force", "--allow-changed-code")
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

    from sweep.store.provenance import code_fingerprint, differences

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


# ---- round 2 (issue 23): --force, unnamed studies, API types, links, the lock, manifests, messages ----
def test_force_refuses_a_folder_whose_manifest_is_not_the_engines(capsys, write_study, tmp_path):
    """Another program's folder with a manifest.json, a report.html and a file named like a traces part:
    with or without --force a refusal naming the folder (no --force suggested), every file unchanged."""
    other = tmp_path / "other"
    (other / "traces").mkdir(parents=True)
    files = {"manifest.json": '{"name": "another program", "parts": 3}', "report.html": "<p>mine</p>",
             "traces/part-b000-c00000.parquet": "not a part"}
    for rel, text in files.items():
        (other / rel).write_text(text)
    for extra in ([], ["--force"]):
        rc, _, err = cli(capsys, "run", write_study(BASE), "--out", other, "--no-progress", *extra)
        assert_one_paragraph(rc, err, f"{str(other / 'manifest.json')!r} is not a manifest this engine can read",
                             "leaves this folder as it is")
        assert "--force" not in err, err
    assert {str(p.relative_to(other)): p.read_text() for p in other.rglob("*") if p.is_file()} == files


def test_unnamed_dict_studies_are_named_by_content_and_the_api_checks_its_arguments(tmp_path, monkeypatch):
    """Two different dict studies without a name go to two folders (results/study-<sha256 of the content>);
    force="no", out=5, a circular dict, non-string keys and load(None) are InputErrors, as in the CLI."""
    monkeypatch.chdir(tmp_path)
    a = {"model": "oscillator", "fixed": {"duration_s": 1.0, "n_steps": 20}, "grid": {"zeta": [0.1, 0.2]}}
    b = {"model": "oscillator", "fixed": {"duration_s": 1.0, "n_steps": 20}, "grid": {"zeta": [0.3]}}
    first = sweep.run(a, progress=False, figures=False)
    second = sweep.run(b, progress=False, figures=False)
    runs = sorted(p.name for p in (tmp_path / "results").iterdir())
    assert len(runs) == 2 and all(n.startswith("study-") for n in runs), runs
    by_name = {n: sweep.load(tmp_path / "results" / n) for n in runs}
    assert sorted(len(df) for df in by_name.values()) == [1, 2]
    assert sorted(df["zeta"].tolist() for df in by_name.values()) == sorted(
        [first["zeta"].tolist(), second["zeta"].tolist()])
    circular = dict(a)
    circular["fixed"] = {"again": circular}
    for call, must in ((lambda: sweep.run(a, force="no", progress=False), "force = 'no' (str) must be True or False"),
                       (lambda: sweep.run(a, out=5, progress=False), "out = '5' (int) must be a path"),
                       (lambda: sweep.run(a, progress="yes"), "progress = 'yes'"),
                       (lambda: sweep.run(circular, progress=False), "contains itself"),
                       (lambda: sweep.run({**a, "grid": {1: [0.1]}}, progress=False), "the key '1' (int)"),
                       (lambda: sweep.load(None), "out = None"),
                       (lambda: sweep.load(3.5), "must be a path")):
        with pytest.raises(sweep.InputError, match=re.escape(must)):
            call()
    assert sorted(p.name for p in (tmp_path / "results").iterdir()) == runs, "nothing else written"


def test_no_write_through_links_inside_the_output_folder(capsys, write_study, tmp_path):
    """A .lock, figures/ or metrics/ that is a symbolic link (to a user's file or folder), or a .lock that is
    a hard link of a user's file, is refused before anything is written: the user's file keeps its bytes,
    the folder outside stays empty."""
    study = write_study('figures = "response"\n' + BASE)
    precious, outside = tmp_path / "precious.txt", tmp_path / "outside"
    precious.write_text("the user's data")
    outside.mkdir()
    for name, target in ((".lock", precious), ("figures", outside), ("metrics", outside)):
        out = tmp_path / f"out-{name.strip('.')}"
        out.mkdir()
        (out / name).symlink_to(target)
        rc, _, err = cli(capsys, "run", study, "--out", out, "--no-progress")
        assert_one_paragraph(rc, err, "holds symbolic links where the engine writes", f"'{name}' ->",
                             "never through a link")
        assert sorted(p.name for p in out.iterdir()) == [name]
    hard = tmp_path / "out-hard"  # a .lock that is a second name of the user's file
    hard.mkdir()
    os.link(precious, hard / ".lock")
    rc, _, err = cli(capsys, "run", study, "--out", hard, "--no-progress")
    assert_one_paragraph(rc, err, "its .lock is a hard link (2 names)")
    assert precious.read_text() == "the user's data" and not any(outside.iterdir())
    out = tmp_path / "o"  # a link planted among the figures of a finished run
    assert cli(capsys, "run", study, "--out", out, "--no-progress", "--no-report")[0] == 0
    (out / "figures" / "response.png").unlink()
    (out / "figures" / "response.png").symlink_to(precious)
    rc, _, err = cli(capsys, "run", study, "--out", out, "--no-progress", "--no-report")
    assert_one_paragraph(rc, err, "'figures/response.png' ->")
    assert precious.read_text() == "the user's data"


def test_a_run_losing_the_race_for_the_parent_folders_never_removes_a_held_lock(tmp_path, monkeypatch):
    """Run A creates the first missing parent and pauses; run B creates the rest and takes the lock; A must
    then be refused by B's lock (not remove it: a third run would then hold the folder beside B)."""
    from sweep.store.folder import Store

    out = tmp_path / "a" / "b" / "out"
    real_mkdir, held = Path.mkdir, []

    def mkdir(self, *args, **kwargs):
        real_mkdir(self, *args, **kwargs)
        if self == tmp_path / "a" and not held:  # A's pause after its first mkdir: B runs meanwhile
            held.append(Store(out))
            held[0].lock()
    monkeypatch.setattr(Path, "mkdir", mkdir)
    with pytest.raises(sweep.InputError, match=f"in use by another sweep run \\(PID {os.getpid()}"):
        Store(out).lock()
    monkeypatch.setattr(Path, "mkdir", real_mkdir)
    assert (out / ".lock").exists() and os.fstat(held[0]._lock_fd).st_ino == os.stat(out / ".lock").st_ino
    with pytest.raises(sweep.InputError, match="in use by another sweep run"):
        Store(out).lock()
    held[0].unlock()


CORRUPTIONS = {
    "parts is a string": lambda m: m["chunks"]["b000-c00000"]["parts"].update(metrics="x"),
    "study_versions = 5": lambda m: m.update(study_versions=5),
    "chunk_sizes {'0': 'x'}": lambda m: m.update(chunk_sizes={"0": "x"}),
    "chunk state 7": lambda m: m["chunks"]["b000-c00000"].update(state=7),
    "buckets [1]": lambda m: m.update(buckets=[1]),
    "figures {}": lambda m: m.update(figures={"a": 1}),
    "rows of a part '2'": lambda m: m["chunks"]["b000-c00000"]["parts"]["metrics"].update(rows="2"),
}


def test_a_manifest_with_wrong_inner_types_is_one_paragraph_in_run_show_and_load(capsys, write_study, tmp_path):
    study = write_study(BASE)
    good = tmp_path / "good"
    assert cli(capsys, "run", study, "--out", good, "--no-progress", "--no-report")[0] == 0
    for what, corrupt in CORRUPTIONS.items():
        out = tmp_path / what.replace(" ", "_").replace("'", "").replace(":", "")
        shutil.copytree(good, out)
        m = json.loads((out / "manifest.json").read_text())
        corrupt(m)
        (out / "manifest.json").write_text(json.dumps(m))
        for args in (("run", study, "--out", out, "--no-progress"), ("show", out), ("report", out)):
            rc, _, err = cli(capsys, *args)
            assert_one_paragraph(rc, err, "is not a manifest this engine can read (damaged: ")
        with pytest.raises(sweep.InputError, match="is not a manifest this engine can read"):
            sweep.load(out)


def test_study_files_devices_and_huge_tables_are_refused_before_memory_runs_out(capsys, write_study, tmp_path):
    """/dev/zero as a study reads at most the size limit; a 1e10-row grid with --max-rows 2e10 and 1e12
    samples are refused with the memory they would need, before the table is built (1e10 rows, not the 1e9
    of the probe: 1e9 rows need ~290 GB, which a large host may have)."""
    rc, _, err = cli(capsys, "run", "/dev/zero", "--no-progress")
    assert_one_paragraph(rc, err, "a study is at most 1,048,576 bytes")
    grid = "\n".join(f"{k} = [{', '.join(str(v) for v in vals)}]" for k, vals in (
        ("zeta", [round(0.001 * i, 3) for i in range(1000)]), ("omega_rad_s", [1.0 + 0.01 * i for i in range(1000)]),
        ("n_steps", list(range(10, 1010))), ("x0_m", [0.1 * i for i in range(1, 11)])))
    big = write_study('model = "oscillator"\n[grid]\n' + grid + "\n", "big")
    rc, _, err = cli(capsys, "run", big, "--max-rows", "20000000000", "--no-progress")
    assert_one_paragraph(rc, err, "the sweep has 10,000,000,000 rows", "GB of memory", "GB available")
    sampled = write_study('model = "oscillator"\n[sample]\nn = 1000000000000\n[sample.ranges]\n'
                          'zeta = [0.0, 1.0]\n', "sampled")
    rc, _, err = cli(capsys, "run", sampled, "--max-rows", str(10 ** 13), "--no-progress")
    assert_one_paragraph(rc, err, "the sweep has 1,000,000,000,000 rows", "GB of memory")


def test_messages_names_temp_files_overrides_and_a_run_with_no_rows(capsys, write_study, tmp_path):
    """name = "abc\\n" is refused; a user's .draft.tmp-2024 is no leftover of the engine (the folder is not
    empty, and the file stays); an override with extra lines is refused, a 10 KB one echoed short; load on a
    run with no finished chunk gives its declared columns."""
    rc, _, err = cli(capsys, "run", write_study('name = "abc\\n"\n' + BASE), "--out", tmp_path / "n",
                     "--no-progress")
    assert_one_paragraph(rc, err, "is not a plain file name")
    user = tmp_path / "drafts"
    user.mkdir()
    (user / ".draft.tmp-2024").write_text("my draft")
    rc, _, err = cli(capsys, "run", write_study(BASE), "--out", user, "--no-progress")
    assert_one_paragraph(rc, err, "is not empty and holds no manifest.json")
    assert (user / ".draft.tmp-2024").read_text() == "my draft"
    rc, _, err = cli(capsys, "run", write_study(BASE), "fixed.duration_s=0.3\n[evil]\nx=1", "--no-progress")
    assert_one_paragraph(rc, err, "spans several lines")
    rc, _, err = cli(capsys, "run", write_study(BASE), "fixed.duration_s=0.3 x=1", "--no-progress")
    assert_one_paragraph(rc, err, "duration_s")
    for value, must in (("x" * 10_000, "zeta = 'xxxx"), ("9" * 10_000, "cannot be read")):
        rc, _, err = cli(capsys, "run", write_study(BASE), "fixed.zeta=" + value, "--no-progress")
        assert_one_paragraph(rc, err, must, "characters)")
        assert len(err) < 400, err
    out = tmp_path / "o"
    assert cli(capsys, "run", write_study(BASE), "--out", out, "--no-progress", "--no-report")[0] == 0
    m = json.loads((out / "manifest.json").read_text())
    for c in m["chunks"].values():
        c.update(state="pending")
        c.pop("parts")
    (out / "manifest.json").write_text(json.dumps(m))
    empty = sweep.load(out)
    assert len(empty) == 0 and {"config_id", "row", "zeta", "x_final_m", "status"} <= set(empty.columns)
