"""A results folder keeps every row it ever computed, by (config_id, precision): a study is the view of the rows
it names; rows a changed study no longer names stay on disk and come back, not recomputed, when a study names
them again; only --prune (those rows) and --force (everything) delete, saying so. A part copied in from another
computation is never adopted; a --force stopped after its reset leaves a folder the same command accepts; a
grow runs its new rows in the chunk shape the folder's rows were compiled with."""
import json
import random

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import sweep
from cli_run import cli
from sweep.store.folder import Store
from sweep.store.growth import aside_text

STUDY = """
model = "oscillator"
name = "keeps"
[fixed]
duration_s = 1.0
x0_m = 1.0
n_steps = 20
[grid]
omega_rad_s = [1.0, 2.0]
zeta = [0.1, 0.2, 0.3]
[output]
traces = 2
"""


def _on_disk(out) -> pd.DataFrame:
    """Every row the folder holds, the view's and the kept ones, with its precision."""
    m = json.loads((out / "manifest.json").read_text())
    view = sweep.load(out)
    view["precision"] = m["precision"]
    return pd.concat([view, sweep.load(out, kept=True)], ignore_index=True)


def test_rows_a_changed_study_no_longer_names_stay_and_come_back(write_study, tmp_path, capsys):
    path, out = write_study(STUDY), tmp_path / "o"
    first = sweep.run(path, out=out, progress=False)
    capsys.readouterr()
    rc, _, err = cli(capsys, "run", path, "--out", out, "grid.zeta=0.5,0.6", "--no-progress", "--no-report")
    assert rc == 0, err
    assert "0 rows kept (same config_id), 6 rows no longer in the study set aside (kept in the folder), " \
           "4 to compute" in err
    kept = sweep.load(out, kept=True)
    assert len(sweep.load(out)) == 4 and sweep.load(out).attrs["kept_rows"] == 6
    assert len(pd.read_parquet(out / "metrics")) == 4  # the folder's parquet dataset is the study's view
    pd.testing.assert_frame_equal(kept.drop(columns=["precision", "row"]).sort_values("config_id").reset_index(drop=True),
                                  first.drop(columns="row").sort_values("config_id").reset_index(drop=True))
    rc, text, _ = cli(capsys, "show", out)
    assert "kept      6 more rows of other studies (other values or precision) are kept in this folder" in text
    # the first study again: its rows come back from the folder, none computed
    rc, _, err = cli(capsys, "run", path, "--out", out, "--no-progress", "--no-report")
    assert rc == 0 and "sweep: 6 rows (0 new, 6 resumed" in err, err
    pd.testing.assert_frame_equal(sweep.load(out), first)
    assert sweep.load(out).attrs["kept_rows"] == 4
    rc, plan, _ = cli(capsys, "plan", path, "--out", out)
    assert "kept      4 rows of other studies (other values or precision) stay in the folder" in plan
    # --prune deletes the kept rows and says so; the view stays
    rc, _, err = cli(capsys, "run", path, "--out", out, "--prune", "--no-progress", "--no-report")
    assert rc == 0 and "--prune: deleted 4 rows of other studies" in err, err
    assert len(sweep.load(out, kept=True)) == 0 and len(list((out / "metrics").iterdir())) == 1
    assert not (out / "kept").exists() or not list((out / "kept").iterdir())
    pd.testing.assert_frame_equal(sweep.load(out), first)
    # --force deletes everything it lists and says how many rows
    rc, _, err = cli(capsys, "run", path, "--out", out, "grid.zeta=0.5", "--no-progress", "--no-report")
    rc, _, err = cli(capsys, "run", path, "--out", out, "--force", "--no-progress", "--no-report")
    assert rc == 0 and "its parts: 2 rows of its study and 6 rows of other studies" in err, err
    assert "6 new, 0 resumed" in err and len(sweep.load(out, kept=True)) == 0


def test_random_study_changes_keep_the_union_of_rows_never_lost_nor_twice(write_study, tmp_path, capsys,
                                                                         x64_restored):
    """Random sequences of grow / shrink / other values / precision flips / traces / --prune on one folder: after
    every run the folder holds exactly the union of the rows computed so far (less those --prune deleted),
    each (config_id, precision) once, with the values of its first computation; the view is the study's rows."""
    rnd = random.Random(34)
    out = tmp_path / "o"
    zetas, omegas = [0.05, 0.1, 0.2, 0.3, 0.5], [1.0, 2.0, 3.0]
    expected: dict = {}  # (config_id, precision) -> x_final_m of its first computation
    for step in range(14):
        z = sorted(rnd.sample(zetas, rnd.randint(1, 4)))
        w = sorted(rnd.sample(omegas, rnd.randint(1, 2)))
        precision = rnd.choice(["float32", "float32", "float64"])
        prune = step > 3 and rnd.random() < 0.15
        text = STUDY.replace("zeta = [0.1, 0.2, 0.3]", f"zeta = {z}").replace(
            "omega_rad_s = [1.0, 2.0]", f"omega_rad_s = {w}").replace("traces = 2", f"traces = {rnd.randint(0, 3)}")
        path = write_study(f'precision = "{precision}"\n' + text)
        view = sweep.run(path, out=out, progress=False, figures=False, prune=prune)
        capsys.readouterr()
        if prune:
            expected = {k: v for k, v in expected.items() if k[1] == precision and k[0] in set(view["config_id"])}
        for cid, x in zip(view["config_id"], view["x_final_m"]):
            expected.setdefault((cid, precision), x)
        disk = _on_disk(out)
        keys = list(zip(disk["config_id"], disk["precision"]))
        assert len(keys) == len(set(keys)), f"step {step}: a row is on disk twice"
        assert set(keys) == set(expected), f"step {step}: rows lost or foreign"
        np.testing.assert_array_equal(disk["x_final_m"].to_numpy(), np.array([expected[k] for k in keys]))
        assert sorted(view["zeta"].unique()) == z and len(view) == len(z) * len(w)
        traces = sweep.load_traces(out)
        n_tr = int(text.split("traces = ")[1].split()[0])
        assert (0 if traces is None else traces["row"].nunique()) == min(n_tr, len(view))


def test_a_float64_study_never_takes_float32_rows(write_study, tmp_path, capsys, x64_restored):
    path, out = write_study(STUDY), tmp_path / "o"
    sweep.run(path, out=out, progress=False)
    capsys.readouterr()
    rc, plan, _ = cli(capsys, "plan", path, "--out", out, "precision=float64")
    assert "0 rows kept (same config_id), 6 rows no longer in the study set aside" in plan
    assert "precision = float32 (this study computes float64: a row's precision is part of its identity)" in plan
    rc, _, err = cli(capsys, "run", path, "--out", out, "precision=float64", "--no-progress", "--no-report")
    assert rc == 0 and "6 new, 0 resumed" in err, err
    m = json.loads((out / "manifest.json").read_text())
    assert m["precision"] == "float64" and {c["precision"] for c in m["chunks"].values()} == {"float64"}
    assert {c["precision"] for c in m["kept"].values()} == {"float32"}
    rc, _, err = cli(capsys, "run", path, "--out", out, "--no-progress", "--no-report")
    assert rc == 0 and "0 new, 6 resumed" in err, err


def test_the_aside_text_names_vector_values_without_a_traceback():
    """A vector parameter (a list in each row) among the rows a grow sets aside: `sweep plan` used to end in
    `TypeError: unhashable type: 'list'`."""
    gone = pd.DataFrame({"config_id": ["a", "b"], "row": [0, 1], "damping": [5.0, 20.0],
                         "speed_profile": [[1.0, 2.0], [1.0, 2.0]], "precision": ["float32"] * 2})
    table = pd.DataFrame({"config_id": ["a", "c"], "damping": [5.0, 40.0],
                          "speed_profile": [[1.0, 2.0], [3.0, 4.0]]})
    text = aside_text(gone, table, ["damping", "speed_profile"], "float32")
    assert "values no longer in the study: damping = 20" in text and "speed_profile" not in text.split("Rows")[0]
    table["speed_profile"] = [[3.0, 4.0]] * 2
    assert "speed_profile = [1.0, 2.0]" in aside_text(gone, table, ["damping", "speed_profile"], "float32")


def _copy_part_in(src, dst, name="b000-c00001"):
    for kind in ("metrics", "traces"):
        if (src / kind / f"part-{name}.parquet").exists():
            (dst / kind / f"part-{name}.parquet").write_bytes((src / kind / f"part-{name}.parquet").read_bytes())


def test_a_part_copied_in_from_another_computation_is_not_adopted(write_study, tmp_path, capsys):
    path = write_study(STUDY)
    other, out = tmp_path / "other", tmp_path / "o"
    sweep.run(path, out=other, chunk=2, progress=False)
    first = sweep.run(path, out=out, chunk=2, progress=False)
    # another computation's part (its values changed) renamed into place over a chunk of this folder
    part = other / "metrics" / "part-b000-c00001.parquet"
    t = pq.read_table(part).to_pandas()
    t["x_final_m"] = 999.0
    pq.write_table(pa.Table.from_pandas(t, preserve_index=False), part)
    _copy_part_in(other, out)
    capsys.readouterr()
    forced = sweep.run(path, out=out, force=True, chunk=2, progress=False)
    assert "6 new, 0 resumed" in capsys.readouterr().err
    pd.testing.assert_frame_equal(forced, first)
    # resume: a chunk not recorded yet (a kill between its rename and its manifest entry) and a part of another
    # folder at its name, written by the engine there with that folder's identity
    sweep.run(path, out=other, force=True, chunk=2, progress=False)
    m = json.loads((out / "manifest.json").read_text())
    m["chunks"]["b000-c00001"] = {"bucket": 0, "rows": 2, "state": "pending"}
    (out / "manifest.json").write_text(json.dumps(m))
    _copy_part_in(other, out)
    capsys.readouterr()
    again = sweep.run(path, out=out, progress=False)
    err = capsys.readouterr().err
    assert "2 new, 4 resumed" in err and "was not written as this folder's part (copied in)" in err, err
    pd.testing.assert_frame_equal(again, first)


def test_a_force_stopped_after_its_reset_leaves_a_folder_the_same_command_accepts(write_study, tmp_path, capsys,
                                                                                  monkeypatch):
    path, out = write_study(STUDY), tmp_path / "o"
    args = ["run", path, "--out", out, "--force", "--no-progress", "--no-report"]
    assert cli(capsys, *args)[0] == 0
    reset = Store.reset

    def stopped(self, previous):
        reset(self, previous)
        raise KeyboardInterrupt
    monkeypatch.setattr(Store, "reset", stopped)
    rc, _, err = cli(capsys, *args)
    assert rc == 130 and "rerun the same command" in err, err
    monkeypatch.setattr(Store, "reset", reset)
    rc, _, err = cli(capsys, *args)
    assert rc == 0 and "6 new" in err, err
    assert len(sweep.load(out)) == 6


def test_a_grow_runs_its_new_rows_in_the_compiled_chunk_shape(write_study, tmp_path, capsys):
    """4 -> 8 -> 2 -> 16 rows: the new rows run in chunks of the size the first run compiled (4), not 8 and 16
    (also after a shrink that computed nothing)."""
    out = tmp_path / "o"
    sizes = []
    for zetas in ([0.1, 0.2], [0.1, 0.2, 0.3, 0.4], [0.1], [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8]):
        path = write_study(STUDY.replace("zeta = [0.1, 0.2, 0.3]", f"zeta = {zetas}").replace("traces = 2",
                                                                                             "traces = 0"))
        rc, plan, _ = cli(capsys, "plan", path, "--out", out)
        sweep.run(path, out=out, progress=False, figures=False)
        m = json.loads((out / "manifest.json").read_text())
        sizes.append(m["chunk_sizes"].get("0"))
        if sizes[-1]:
            assert f"  {sizes[-1]:>5}  " in plan, plan  # the plan says the size the run uses
    assert sizes == [4, 4, None, 4]


def test_kills_at_random_writes_of_grows_lose_no_kept_row(write_study, tmp_path, capsys, monkeypatch):
    """Study versions that set rows aside and take them back, each run killed at a random file replace (a
    part, a carried or kept part, the manifest) and run again: the folder always holds the union, each row once."""
    import store_faults

    rnd = random.Random(7)
    out = tmp_path / "o"
    versions = ["zeta = [0.1, 0.2]", "zeta = [0.2, 0.3, 0.5]", "zeta = [0.1, 0.5]"]
    expected: set = set()
    for step in range(6):
        path = write_study(STUDY.replace("zeta = [0.1, 0.2, 0.3]", versions[step % 3]).replace(
            "traces = 2", f"traces = {step % 3}"))
        at, calls = rnd.randint(1, 8), []

        def hook(point, name):
            calls.append(name)
            if len(calls) == at:
                raise KeyboardInterrupt
        store_faults.install(monkeypatch.setattr, hook)
        try:
            sweep.run(path, out=out, chunk=2, progress=False, figures=False)
        except sweep.Interrupted:
            pass
        store_faults.install(monkeypatch.setattr, None)
        view = sweep.run(path, out=out, chunk=2, progress=False, figures=False)
        capsys.readouterr()
        expected |= set(view["config_id"])
        disk = _on_disk(out)
        assert len(disk) == len(set(disk["config_id"])), f"step {step}: a row is on disk twice"
        assert set(disk["config_id"]) == expected, f"step {step}: rows lost"
