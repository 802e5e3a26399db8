"""Bad input: each gets a one-paragraph error naming the field, the value and what is allowed, exit 2,
and nothing written."""
import pytest

from sweep.cli import main

GOOD = """
model = "oscillator"
[fixed]
x0_m = 1.0
[grid]
zeta = [0.1, 0.2]
"""


def run_cli(capsys, *args):
    rc = main(["run", *map(str, args), "--no-progress"])
    err = capsys.readouterr().err
    return rc, err


@pytest.mark.parametrize("text, must_contain", [
    ('model = "nosuch"\n', ["model", "'nosuch'", "oscillator"]),
    ('model = "oscillator"\n[grid]\nzetta = [0.1]\n', ["zetta", "did you mean 'zeta'", "omega_rad_s"]),
    ('model = "oscillator"\n[fixed]\nomega_rad_s = "fast"\n', ["omega_rad_s", "'fast'", "a number in (0.0, 10000.0]"]),
    ('model = "oscillator"\n[fixed]\nn_steps = 2.5\n', ["n_steps", "2.5", "an integer in [1, 1000000]"]),
    ('model = "oscillator"\n[grid]\nzeta = [0.1, 11.0]\n', ["zeta", "11.0", "[-10.0, 10.0]", "[grid]"]),
    ('model = "oscillator"\n[fixed]\nomega_rad_s = 0.0\n', ["omega_rad_s", "0.0", "(0.0, 10000.0]"]),
    ('model = "oscillator"\n[grid]\nzeta = []\n', ["zeta", "empty", "at least one value"]),
    ('model = "oscillator"\n[grid]\nzeta = 0.1\n', ["zeta", "must be a list"]),
    ('model = "oscillator"\n[fixed]\nzeta = 0.1\n[grid]\nzeta = [0.2]\n', ["zeta", "[fixed]", "[grid]"]),
    ('model = "oscillator"\n[[cases]]\ncase = "a"\nzeta = 20.0\n', ["zeta", "20.0", "cases", "#1"]),
    ('model = "oscillator"\n[sample]\nmethod = "halton"\nn = 4\n[sample.ranges]\nzeta = [0.0, 1.0]\n',
     ["method", "'halton'", "sobol"]),
    ('model = "oscillator"\n[sample]\nn = 0\n[sample.ranges]\nzeta = [0.0, 1.0]\n', ["n = 0", ">= 1"]),
    ('model = "oscillator"\n[sample]\nn = 4\n[sample.ranges]\nomega_rad_s = {low = 0.0, high = 2.0, log = true}\n',
     ["omega_rad_s", "(0.0, 10000.0]"]),
    ('model = "oscillator"\n[sample]\nn = 4\n[sample.ranges]\nzeta = [0.5, 0.1]\n', ["zeta", "low must not exceed high"]),
    ('model = "oscillator"\ncolour = "red"\n', ["colour", "allowed keys"]),
    ('model = "oscillator"\n[grid\nzeta = [0.1]\n', ["not valid TOML", "line"]),
    ('model = "oscillator"\n[fixed]\nomega_rad_s = 1000.0\nn_steps = 10\n', ["omega_rad_s", "1000.0", "n_steps", "row 0"]),
    ('model = "oscillator"\n[output]\ntraces = -1\n', ["traces", "-1"]),
    ('[grid]\nzeta = [0.1]\n', ["`model` is required", "oscillator"]),
])
def test_bad_study_is_a_clear_error(capsys, write_study, tmp_path, text, must_contain):
    out = tmp_path / "out"
    rc, err = run_cli(capsys, write_study(text), "--out", out)
    assert rc == 2
    assert err.startswith("Error:") and "Traceback" not in err
    assert err.strip().count("\n") == 0, "one paragraph"
    for s in must_contain:
        assert s in err, (s, err)
    assert not out.exists(), "nothing half-written"


def test_grid_too_large_is_refused_unless_confirmed(capsys, write_study, tmp_path):
    vals = ", ".join(str(0.01 * i) for i in range(100))
    text = f'model = "oscillator"\n[grid]\nzeta = [{vals}]\nx0_m = [{vals}]\nomega_rad_s = [{", ".join(str(0.01 * (1 + i)) for i in range(101))}]\n'
    out = tmp_path / "out"
    rc, err = run_cli(capsys, write_study(text), "--out", out)
    assert rc == 2 and "1,010,000 rows" in err and "--max-rows 1010000" in err
    assert not out.exists()
    # the same check is what --max-rows relaxes (expansion only: running a million rows is not a unit test)
    from sweep.input.space import expand
    from sweep.input.study import load_study
    assert len(expand(load_study(tmp_path / "s.toml"), max_rows=1_010_000)) == 1_010_000


def test_unreadable_and_missing_study(capsys, tmp_path):
    rc, err = run_cli(capsys, tmp_path / "missing.toml")
    assert rc == 2 and "does not exist" in err
    (tmp_path / "bin.toml").write_bytes(b"\xff\xfe\x00model")
    rc, err = run_cli(capsys, tmp_path / "bin.toml")
    assert rc == 2 and "cannot be read" in err


def test_output_path_that_is_a_file(capsys, write_study, tmp_path):
    f = tmp_path / "afile"
    f.write_text("x")
    rc, err = run_cli(capsys, write_study(GOOD), "--out", f)
    assert rc == 2 and "is a file" in err and str(f) in err
    assert f.read_text() == "x"


def test_output_dir_of_something_else_is_refused(capsys, write_study, tmp_path):
    d = tmp_path / "mine"
    d.mkdir()
    (d / "notes.txt").write_text("keep me")
    rc, err = run_cli(capsys, write_study(GOOD), "--out", d)
    assert rc == 2 and "not a sweep output" in err
    assert (d / "notes.txt").read_text() == "keep me"


def test_bad_options(capsys, write_study, tmp_path):
    rc, err = run_cli(capsys, write_study(GOOD), "--out", tmp_path / "o", "--chunk", "0")
    assert rc == 2 and "chunk = 0" in err
    rc, err = run_cli(capsys, write_study(GOOD), "--out", tmp_path / "o", "--max-rows", "-5")
    assert rc == 2 and "max_rows = -5" in err
