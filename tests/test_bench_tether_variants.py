"""bench_tether.py's lever variants build valid tables (no compile): a variant that sets n_links or record_dt_s
does so once, at full size and in the small mode the scripts are tested with."""
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import bench_tether  # noqa: E402
from sweep_models.tether.backend import problem  # noqa: E402
from sweep_models.tether.options import Backend  # noqa: E402

NAMES = [k for k, v in bench_tether.VARIANTS.items() if v[0].get("backend") != "warp" or not problem(Backend.WARP)]


@pytest.mark.parametrize("small", [False, True])
def test_every_variant_makes_its_table(tmp_path, small):
    for spec in bench_tether.variant_specs(NAMES, tmp_path, small):
        fixed = bench_tether.VARIANTS[spec["name"]][0]
        _, t = bench_tether.make_table({**spec, "n": 4})
        assert len(t) == 4
        assert set(t["n_links"]) == {3 if small else fixed.get("n_links", 28)}
        for k in ("dt_s", "eq_timeconst_s", "bridle", "solver_iterations", "backend"):
            if k in fixed:
                assert set(t[k]) == {fixed[k]}, (spec["name"], k)


def test_fewer_links_variants_change_the_structure(tmp_path):
    (spec,) = bench_tether.variant_specs(["links12"], tmp_path)
    _, t = bench_tether.make_table({**spec, "n": 2})
    assert set(t["n_links"]) == {12}
