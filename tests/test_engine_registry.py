"""Models come from the entry-point group `sweep.models`: a model package outside this repository that is
not a ModelBase subclass is listed and runs through `sweep.run` with no edit here; an object that lacks a
member of the Model interface is refused naming it. `--resume` only resumes."""
import json
from pathlib import Path

import numpy as np
import pytest

import external_model as ext
import sweep
from sweep import registry
from sweep.cli import info, main
from sweep.execute.plan import plan_text
from sweep.model import MODEL_MEMBERS, ModelBase, missing_members

STUDY = {"model": ext.NAME, "name": "ext", "fixed": {"duration_s": 3.0},
         "grid": {"tau_s": [0.5, 2.0], "x0_m": [1.0, -2.0], "n_steps": [11, 31]}, "output": {"traces": 3}}


@pytest.fixture
def external(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(ext.install(tmp_path / "site")))


def test_external_model_is_listed_and_runs(external, tmp_path):
    assert ext.NAME in registry.available() and "oscillator" in registry.available()
    model = registry.get_model(ext.NAME)
    assert not isinstance(model, ModelBase) and missing_members(model) == []
    df = sweep.run(STUDY, out=tmp_path / "out", progress=False, figures=False)
    assert len(df) == 8 and (df["status"] == "ok").all() and df["n_steps"].nunique() == 2
    want = [ext.exact_final(x0, tau, 3.0) for x0, tau in zip(df["x0_m"], df["tau_s"])]
    np.testing.assert_allclose(df["x_final_m"], want, rtol=2e-7)  # float32: measured 4.4e-8 relative
    tr = sweep.load_traces(tmp_path / "out")
    assert sorted(tr["row"].unique()) == [0, 1, 2]
    first = tr[tr["row"] == 0]
    assert len(first) == 11 and first["t_s"].iloc[-1] == pytest.approx(3.0)
    m = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert m["model"] == ext.NAME and m["columns"]["time_trace"] == "t_s"
    plan = plan_text(STUDY, tmp_path / "fresh")
    assert "ext (model ext_decay)" in plan
    assert "rows      8 (3 with traces) in 2 buckets" in plan and "warnings  none" in plan
    assert ext.NAME in info()


def test_a_model_without_a_member_of_the_interface_is_refused_naming_it(external):
    assert "build" in MODEL_MEMBERS
    with pytest.raises(TypeError, match=r"ext_broken.*lacks \[.*'build'"):
        registry.get_model("ext_broken")


def test_resume_flag_only_resumes(write_study, tmp_path, capsys):
    path = write_study('model = "oscillator"\n[fixed]\nduration_s = 1.0\nn_steps = 50\n[grid]\nzeta = [0.1, 0.2]\n')
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--resume", "--no-progress", "--no-report"]) == 2
    assert "holds no earlier run to resume" in capsys.readouterr().err and not out.exists()
    assert main(["run", str(path), "--out", str(out), "--no-progress", "--no-report"]) == 0
    capsys.readouterr()
    assert main(["run", str(path), "--out", str(out), "--resume", "--no-progress", "--no-report"]) == 0
    assert "already complete" in capsys.readouterr().err
    assert main(["run", str(path), "--out", str(out), "--resume", "--no-progress", "--no-report",
                 "grid.zeta=0.1,0.3"]) == 2
    assert "the study changed" in capsys.readouterr().err
    assert len(sweep.load(out)) == 2  # the refused run changed nothing


def test_every_model_folder_is_packaged_and_registered():
    """models/<name>/ installs as sweep_models.<name> (pyproject's explicit package list) and is registered in
    the entry-point group; no top-level package `models` is installed."""
    import tomllib

    root = Path(__file__).resolve().parents[1]
    conf = tomllib.loads((root / "pyproject.toml").read_text())
    packages = set(conf["tool"]["setuptools"]["packages"])
    folders = {p.parent.name for p in (root / "models").glob("*/__init__.py")}
    assert {f"sweep_models.{f}" for f in folders} <= packages, "a model folder is missing from the package list"
    assert not any(p == "models" or p.startswith("models.") for p in packages)
    assert conf["tool"]["setuptools"]["package-dir"] == {"sweep_models": "models"}
    eps = conf["project"]["entry-points"]["sweep.models"]
    assert eps == {f: f"sweep_models.{f}:MODEL" for f in folders}
