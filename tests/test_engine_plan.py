"""One planning path: the chunk sizes `sweep plan` prints are the ones the run then uses, for a fresh run, a
resume (which keeps the earlier run's sizes, whatever --chunk says) and a grow (which plans only the rows
it computes)."""
import json

from sweep.api import run
from sweep.execute.plan import plan_study

STUDY = """
model = "oscillator"
name = "plan"
[fixed]
duration_s = 1.0
x0_m = 1.0
[grid]
omega_rad_s = [1.0, 2.0]
zeta = [0.0, 0.1, 0.5]
n_steps = [20, 30]
[output]
traces = 2
"""


def planned(path, out, **kw) -> dict[int, int]:
    return {b["index"]: b["chunk_size"] for b in plan_study(path, out, **kw)["buckets"]}


def used(out) -> dict[int, int]:
    m = json.loads((out / "manifest.json").read_text())
    return {b["index"]: b["chunk_size"] for b in m["buckets"]}


def test_plan_and_run_use_the_same_chunk_sizes_fresh_resumed_and_grown(write_study, tmp_path):
    path, out = write_study(STUDY), tmp_path / "o"
    fresh = planned(path, out, chunk=2)
    assert fresh == {0: 2, 1: 2}
    run(path, out, chunk=2, progress=False, figures=False)
    assert used(out) == fresh
    # a resume keeps the earlier run's chunk sizes; without --chunk the size chosen afresh would be 8
    assert planned(path, tmp_path / "elsewhere") == {0: 8, 1: 8}
    resumed = planned(path, out)
    assert resumed == {0: 2, 1: 2}
    run(path, out, progress=False, figures=False)
    assert used(out) == resumed
    # a grow plans the rows it computes: one new zeta, 2 rows per bucket (the whole table's buckets: 8 rows)
    path.write_text(STUDY.replace("zeta = [0.0, 0.1, 0.5]", "zeta = [0.0, 0.1, 0.5, 0.9]"))
    plan = plan_study(path, out)
    assert plan["mode"] == "grow" and [b["rows"] for b in plan["buckets"]] == [2, 2]
    grown = {b["index"]: b["chunk_size"] for b in plan["buckets"]}
    assert grown == {0: 2, 1: 2}
    run(path, out, progress=False, figures=False)
    assert used(out) == grown
    # and the resume of the grown folder (its carried rows left out of the buckets)
    assert planned(path, out) == used(out)
