"""The paths a user takes, end to end: every shipped study through `sweep run` (figures and the report,
the page drawn in headless Chromium), and every command the README and `sweep run --help` show, run in a
fresh folder.

CPU size. The studies whose shipped size is a GPU's, or minutes on a 2-core CPU, run here with the
overrides in STUDIES (each says why); the tether ones all take the smoke study's structure (3 links, a
3-branch one-link bridle, dt 2 ms, 5 s) and chunks of 4 rows, so that they share one compiled program
through the persistent compile cache (the tracing of the MJX rollout is still paid per run: ~10-25 s).
A study or an example that cannot run here is skipped by name, with the reason (SKIPPED, README_SKIPPED).
"""
from __future__ import annotations

import contextlib
import io
import json
import os
import re
import shlex
import shutil
from pathlib import Path

import pytest

from browser import NO_CHROMIUM, chromium, figures_on_page, render_dom, rendered
from cli_run import cli
from sweep.cli import EPILOG_RUN, main

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
SUMMARY = re.compile(r"^sweep: [\d,]+ rows \([\d,]+ new, [\d,]+ resumed, [\d,]+ not ok\) in [\d.]+ s: compile "
                     r"[\d.]+ s, run [\d.]+ s \(.*cfg/s\) on .* -> ", re.M)

# The smoke study's structure, the one tether program the CPU-size runs share (with --chunk 4).
TETHER_SHAPE = ["fixed.branch_links=1", "fixed.n_branches=3", "fixed.dt_s=0.002", "fixed.duration_s=5",
                "fixed.final_window_s=1", "fixed.eq_timeconst_s=0.004",
                "fixed.record_dt_s=0.02", "--chunk", "4"]
TETHER_CPU = ["fixed.n_links=3", *TETHER_SHAPE]
# The chatter studies at CPU size: the smoke study's 32 tooth-angle samples (a compile costs ~10-60 s);
# the lobes robot studies: 20 SD intervals (lobes_smoke's), 8 scan depths and 6 bisections.
CHATTER_CPU = ["fixed.n_phi=32"]
LOBES_CPU = ["fixed.n_intervals=20", "fixed.n_scan=8", "fixed.n_bisect=6"]

# study -> (overrides, why those overrides); [] = as shipped
STUDIES = {
    "smoke": ([], "CPU-sized as shipped (run by the README's set-up command: test_readme_commands...)"),
    "oscillator_demo": ([], "CPU-sized as shipped"),
    "chatter_smoke": ([], "CPU-sized as shipped"),
    "lobes_smoke": ([], "CPU-sized as shipped"),
    "paper_tests": (TETHER_CPU, "the paper's 36-link structure for 60 s is a GPU's size (minutes per row on a CPU)"),
    "damping_sweep": (TETHER_CPU + ["grid.damping=1,10,40"],
                      "24 rows of 8 links x 40 s: minutes of CPU; 3 dampings x 3 winds on the smoke structure"),
    "link_count": (["grid.n_links=2,3", *TETHER_SHAPE],
                   "up to 16 links for 30 s: a compile per link count, minutes on a CPU; two small link counts"),
    "bending": (TETHER_CPU, "10 links for 30 s: the smoke structure (the force still bends the 3-link line)"),
    "step_sequence": (TETHER_CPU + ["fixed.drag_model=paper"],
                      "10 links for 100 s, two drag laws: the smoke structure for 5 s (the first step), one law"),
    "chatter_posture_map": (CHATTER_CPU + ["grid.tcp_x_m=1.23,1.805,2.38", "grid.tcp_y_m=-0.571,0.0,0.571",
                                           "grid.tool_angle_deg=0.0,90.0,180.0"],
                            "1800 rows: a 3 x 3 x 3 grid of the same map"),
    "chatter_feed_direction": (CHATTER_CPU + ["grid.feed_dir_deg=0.0,90.0,180.0,270.0", "grid.depth_mm=1.0,4.0"],
                               "720 rows: 4 feed directions x 2 depths at the four postures"),
    "chatter_criterion_vs_eig": (CHATTER_CPU + ["sample.n=32", "grid.milling=down"],
                                 "16000 rows in 4 programs: 32 samples per deformation definition, down milling"),
    "lobes_postures": (LOBES_CPU + ["grid.spindle_rpm=600.0,1800.0,3000.0,4200.0", "grid.depth_mm=0.25,2.3409"],
                       "5280 rows: 4 speeds x 2 depths at the five postures"),
    "lobes_posture_map": (LOBES_CPU + ["grid.tcp_x_m=1.5333,2.0667", "grid.tcp_y_m=-0.3333,0.3333",
                                       "grid.spindle_rpm=546,1483,4024"], "784 rows: 2 x 2 positions x 3 speeds"),
    "lobes_zoa_vs_sd": (LOBES_CPU + ["grid.spindle_rpm=600.0,1800.0,3000.0,4200.0"], "88 speeds: 4, both methods"),
}
SKIPPED = {
    "tune_damping": "a [tune] study: it runs through `sweep tune`, not `sweep run` (about 4.5 min on a 2-core CPU, "
                    "README 'Tuning'); gradient tuning at CPU size is tests/test_tune_tether.py",
    "tune_settle": "a [tune] study: it runs through `sweep tune`, not `sweep run` (minutes on a 2-core CPU); "
                   "gradient tuning at CPU size is tests/test_tune_tether.py",
    "steady_profile": "a [tune] study: it runs through `sweep tune`, not `sweep run` (its compile alone is minutes "
                      "on a 2-core CPU); the design by gradient at CPU size is tests/test_tune_steady.py",
    "steady_feedback": "a [tune] study: it runs through `sweep tune`, not `sweep run` (the joint design of the "
                       "profile and the swing feedback: minutes on a 2-core CPU); at CPU size in "
                       "tests/test_tune_feedback.py",
}


# Two groups for parallel workers (tests/conftest.py), of about the same time, that share no program: the
# tether studies and the README's commands (one smoke-structure program, the README's set-up run of the
# smoke study), and the rest (chatter, lobes, oscillator).
TETHER_GROUP = pytest.mark.xdist_group("tests/test_user_paths.py:tether")
OTHERS_GROUP = pytest.mark.xdist_group("tests/test_user_paths.py:others")
TETHER_STUDIES = {"smoke", "paper_tests", "damping_sweep", "link_count", "bending", "step_sequence"}


def _study_params():
    out = []
    for name in sorted(STUDIES):
        out.append(pytest.param(name, id=name, marks=TETHER_GROUP if name in TETHER_STUDIES else OTHERS_GROUP))
    return out


@OTHERS_GROUP
def test_every_shipped_study_is_run_or_skipped_by_name():
    assert TETHER_STUDIES == {n for n in STUDIES if _model_of(n) == "tether"}, "TETHER_GROUP: the tether studies"
    shipped = {p.stem for p in (ROOT / "studies").glob("*.toml")}
    assert shipped == set(STUDIES) | set(SKIPPED), \
        f"new or removed studies: {sorted(shipped ^ (set(STUDIES) | set(SKIPPED)))}; add each to STUDIES (with " \
        f"its CPU-size overrides) or SKIPPED (with the reason)"
    assert not set(STUDIES) & set(SKIPPED)
    for name, why in SKIPPED.items():
        assert "[tune]" in (ROOT / "studies" / f"{name}.toml").read_text(), f"{name}: skipped as a tune study"


def _model_of(name: str) -> str:
    return re.search(r'^model *= *"([a-z_]+)"', (ROOT / "studies" / f"{name}.toml").read_text(), re.M).group(1)


def assert_report_drawn(out: Path, profile: Path) -> None:
    """The run's report page renders in headless Chromium with every figure drawn (plotly's and the model's
    PNGs); skips, saying so, without Chromium."""
    page = out / "report.html"
    assert page.is_file(), "sweep run writes the report"
    n = figures_on_page(page.read_text())
    assert n >= 1
    if chromium() is None:
        pytest.skip(NO_CHROMIUM)
    got = rendered(render_dom(page, profile))
    assert got == (n, n), f"{page}: figures drawn/on the page {got}, {n} figures in the HTML"


def assert_ran(rc: int, err: str, out: Path) -> None:
    assert rc == 0, err[-3000:]
    assert "Traceback" not in err, err[-3000:]
    assert SUMMARY.search(err), f"no summary line: {err[-1500:]}"
    assert "sweep: figure " not in err, f"a figure failed: {err[-1500:]}"
    assert (out / "run.log").is_file() and SUMMARY.search((out / "run.log").read_text())


@pytest.mark.parametrize("name", _study_params())
def test_every_shipped_study_runs_end_to_end_with_its_report(name, tmp_path, capsys, request):
    overrides, _why = STUDIES[name]
    if name in RUN_BY_README:  # the same command as the README's set-up: that run is checked here
        work, runs = request.getfixturevalue("readme_setup")
        (rc, err), out = runs[RUN_BY_README[name]], work / "results" / name
    else:
        out = tmp_path / "out"
        rc, _, err = cli(capsys, "run", ROOT / "studies" / f"{name}.toml", *overrides, "--out", out)
    assert_ran(rc, err, out)
    manifest = json.loads((out / "manifest.json").read_text())
    if manifest["study"]["effective"].get("figures"):
        assert manifest["figures"], "the study names figures: they are drawn"
        assert all((out / "figures" / f).is_file() for f in manifest["figures"])
    assert_report_drawn(out, tmp_path / "profile")


# ---- the README's commands, in a fresh folder ----
SETUP_SKIPPED = {
    "python3.12 -m venv .venv": "the test runs inside this installed environment (CI makes it with a Python >= 3.12)",
    ".venv/bin/pip install -e \".[test]\"": "the test runs inside this installed environment (CI installs it so)",
    ".venv/bin/python -m pytest": "the test suite itself (CI runs it)",
}
README_SKIPPED = {
    "sweep tune studies/tune_damping.toml": "gradient tuning: about 4.5 min on a 2-core CPU (README: 266 s); "
                                            "tested at CPU size in tests/test_tune_tether.py",
}
# Where the test substitutes CPU-size overrides (appended: the last value of a key wins).
README_CPU = {
    "sweep run studies/damping_sweep.toml": TETHER_CPU,
    "sweep tune studies/tune_damping.toml tune.steps=5": ["tune.steps=1", "fixed.duration_s=0.5", "--no-progress"],
}
# Examples of a refused input: the exit code they give (one paragraph, no traceback).
README_REFUSED = {"sweep run /dev/zero": 2}
# Examples that name runs by placeholders: the runs the commands before them made.
README_CONCRETE = {
    "sweep compare a b": "sweep compare results/smoke results/damping_sweep",
    "sweep export results/x --csv x.csv": "sweep export results/damping_sweep --csv damping_sweep.csv",
    "sweep info MODEL": "sweep info tether",
}
RUN_BY_README = {"smoke": ".venv/bin/sweep run studies/smoke.toml --device cpu"}
SYNOPSIS_SKIPPED = {
    "tune": "gradient tuning takes minutes on a CPU (see README_SKIPPED)",
}


def bash_block_commands(text: str) -> list[str]:
    """The commands of the README's ```bash blocks, one per `&&`-joined part."""
    cmds = []
    for block in re.findall(r"```bash\n(.*?)```", text, flags=re.S):
        for line in block.splitlines():
            cmds += [c.strip() for c in line.split("&&") if c.strip() and not c.strip().startswith("#")]
    return cmds


def inline_examples(text: str) -> list[str]:
    """`sweep SUBCOMMAND args...` code spans of the README with concrete arguments (no `<name>`, `...` or
    bare subcommand: those are the usage mentions)."""
    spans = re.findall(r"`((?:\.venv/bin/)?sweep (?:run|plan|show|ls|compare|report|export|info|tune)\b[^`]*)`",
                       text)
    out = []
    for s in (" ".join(s.split()) for s in spans):
        if "<" in s or "..." in s or len(s.split()) < 3:
            continue
        out.append(s)
    return list(dict.fromkeys(out))


def synopsis_lines(text: str) -> list[str]:
    """The command synopsis under "## Using it": one `sweep SUBCOMMAND ...` line each (continuations joined)."""
    block = re.search(r"## Using it\n\n```\n(.*?)```", text, flags=re.S).group(1)
    lines = []
    for line in block.splitlines():
        if line.startswith("sweep "):
            lines.append(line)
        elif line.strip() and lines:
            lines[-1] += " " + line.strip()
    return lines


def _sweep_argv(cmd: str) -> list[str]:
    argv = shlex.split(cmd)
    assert argv[0] in ("sweep", ".venv/bin/sweep"), cmd
    return argv[1:]


def _fresh_folder(path: Path) -> Path:
    """A folder like a fresh clone's for the commands: the studies, no results yet."""
    path.mkdir()
    shutil.copytree(ROOT / "studies", path / "studies")
    return path


@pytest.fixture
def fresh_folder(tmp_path, monkeypatch):
    work = _fresh_folder(tmp_path / "work")
    monkeypatch.chdir(work)
    return work


@pytest.fixture(scope="module")
def readme_setup(tmp_path_factory):
    """The README's set-up commands, run once in a fresh folder: (folder, {command: (exit code, stderr)})."""
    work = _fresh_folder(tmp_path_factory.mktemp("readme") / "work")
    runs, cwd = {}, os.getcwd()
    os.chdir(work)
    try:
        for cmd in bash_block_commands(README.read_text()):
            if cmd in SETUP_SKIPPED:
                continue
            assert cmd.startswith(".venv/bin/sweep "), f"a README set-up command the test does not know: {cmd!r}"
            err = io.StringIO()
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                rc = main(_sweep_argv(cmd))
            runs[cmd] = (rc, err.getvalue())
    finally:
        os.chdir(cwd)
    return work, runs


@TETHER_GROUP
def test_readme_commands_run_in_a_fresh_folder(readme_setup, capsys, tmp_path, monkeypatch):
    text = README.read_text()
    work, runs = readme_setup
    assert list(runs) == [RUN_BY_README["smoke"]], list(runs)
    rc, err = runs[RUN_BY_README["smoke"]]
    assert_ran(rc, err, work / "results" / "smoke")
    assert_report_drawn(work / "results" / "smoke", tmp_path / "profile")
    monkeypatch.chdir(work)
    examples = inline_examples(text)
    assert examples, "the README shows commands"
    for cmd in examples:
        if cmd in README_SKIPPED or "--backend ray" in cmd:
            continue  # ray: needs a cluster (README: "Many machines"); tested in tests/test_engine_ray.py
        extra = next((v for k, v in README_CPU.items() if cmd.startswith(k)), [])
        argv = _sweep_argv(README_CONCRETE.get(cmd, cmd)) + list(extra)
        rc, _, err = cli(capsys, *argv)
        if cmd in README_REFUSED:
            assert rc == README_REFUSED[cmd] and "Traceback" not in err and err.count("\n\n") == 0, f"{cmd}: {err}"
            continue
        assert rc == 0, f"{cmd}: {err[-2000:]}"
        if argv[0] == "run":
            assert SUMMARY.search(err), f"{cmd}: {err[-1500:]}"
    assert set(README_SKIPPED) | set(README_CONCRETE) | set(README_REFUSED) <= set(examples), \
        "an example named here left the README"


@OTHERS_GROUP
def test_readme_synopsis_commands_work_as_written(fresh_folder, capsys):
    """Each line of the README's command synopsis, with its placeholders filled in: a run of a small study,
    then every reading command on it, the `[-]METRIC` of `--sort` included."""
    study = fresh_folder / "studies" / "demo.toml"
    study.write_text((ROOT / "studies" / "oscillator_demo.toml").read_text().replace(
        'name = "oscillator_demo"', 'name = "demo"'))
    run = ["run", "studies/demo.toml", "grid.n_steps=200", "grid.zeta=0.0,0.1", "--no-progress"]
    concrete = {
        "plan": [["plan", "studies/demo.toml", "grid.zeta=0.0,0.5"]],
        "run": [run, ["run", "studies/demo.toml", "grid.n_steps=200", "grid.zeta=0.0,0.1", "--out",
                      "results/demo_copy", "--dry-run"],
                ["run", "studies/demo.toml", "grid.n_steps=200", "grid.zeta=0.0,0.1", "--out", "results/b",
                 "--chunk", "4", "--device", "cpu", "--max-rows", "100", "--no-progress", "--no-figures",
                 "--no-report", "--backend", "local", "--stall-after", "600"]],
        "show": [["show", "results/demo", "--sort", "-energy_final_j_per_kg", "--top", "3", "--columns",
                  "zeta,omega_rad_s,energy_final_j_per_kg"], ["show", "results/demo", "--sort", "x_min_m"]],
        "ls": [["ls"], ["ls", "results"]],
        "compare": [["compare", "results/demo", "results/b", "--metrics", "x_final_m,x_min_m"],
                    ["compare", "results/demo", "results/b", "--report", "compare.html"]],
        "report": [["report", "results/demo", "--sort", "-x_final_m"]],
        "export": [["export", "results/demo", "--csv", "demo.csv"]],
        "info": [["info"], ["info", "oscillator"]],
    }
    lines = synopsis_lines(README.read_text())
    subs = [line.split()[1] for line in lines]
    assert set(subs) == set(concrete) | set(SYNOPSIS_SKIPPED), \
        f"synopsis subcommands {sorted(set(subs))}: give each a concrete instance here"
    for line in lines:  # every option of the synopsis is used by an instance
        sub = line.split()[1]
        if sub in SYNOPSIS_SKIPPED:
            continue
        used = {a for argv in concrete[sub] for a in argv}
        for opt in re.findall(r"--[a-z][a-z-]*", line):
            assert opt in used or opt in ("--out", "--force", "--allow-changed-code", "--address"), \
                f"{line!r}: {opt} is not exercised"
    order = ["run", "plan", "show", "ls", "compare", "report", "export", "info"]
    for sub in order:
        for argv in concrete[sub]:
            rc, out, err = cli(capsys, *argv)
            assert rc == 0, f"sweep {' '.join(argv)}: {err[-2000:]}"
            assert "Traceback" not in err
            if argv[:2] == ["show", "results/demo"] and argv[3].startswith("-"):
                assert "(largest first)" in out and "energy_final_j_per_kg" in out
    assert (fresh_folder / "demo.csv").read_text().startswith("config_id,row,")


@OTHERS_GROUP
def test_run_help_override_examples_are_valid(capsys, tmp_path):
    """Each line of `sweep run --help`'s override examples, given to `sweep plan` on the damping study."""
    lines = [line for line in EPILOG_RUN.split("\n\n")[0].splitlines()[1:] if line.strip()]
    assert lines
    for line in lines:
        tokens = [t for t in line.split() if "=" in t or t.startswith("~")]
        tokens = [t for t in tokens if re.match(r"~?[a-z_.]+(=|$)", t)]
        assert tokens, line
        rc, _, err = cli(capsys, "plan", ROOT / "studies" / "damping_sweep.toml", *tokens,
                             "--out", tmp_path / "o")
        assert rc == 0, f"{line!r} -> {tokens}: {err}"
