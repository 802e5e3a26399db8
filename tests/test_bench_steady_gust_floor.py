"""bench/steady_gust_floor.py on the tiny steady tether of tests/test_tune_steady.py (CPU, forward only): the
gust's part of each design's swing is the difference of its runs with and without the gust, zero where the
batch has no gust, and the parts add up; a folder that is no steady tune is refused with exit 2."""
import sys
from pathlib import Path

import numpy as np
import pytest

from sweep.input.space import expand
from sweep.input.study import parse_study
from sweep.tune.spec import parse_tune
from test_tune_steady import TINY

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import steady_gust_floor  # noqa: E402


@pytest.fixture(scope="module")
def floor():
    """Over the tiny study's 2 conditions, the first without its gust (amplitude 0)."""
    from sweep.tune.objective import make_objective
    from sweep.tune.steady import Key

    study = parse_study(TINY.replace('channels = ["pitch_deg"]\n',
                                     'channels = ["pitch_deg"]\nbaselines = ["step", "ramp"]\n'))
    spec = parse_tune(study)
    obj = make_objective(study, spec, expand(study))
    values = spec.extra.batch.draw()
    key = Key(steady_gust_floor.GUST)
    values[key] = values[key] * np.array([0.0, 1.0])
    tuned = {"tuned": np.asarray(spec.init) + np.array([0.3, -0.2, 0.1])}
    return steady_gust_floor.gust_floor(study, spec, obj, tuned, values, reference="step")


def test_the_gust_part_is_zero_without_a_gust_and_the_parts_add_up(floor):
    assert list(floor) == ["step", "ramp", "tuned"]
    for label, m in floor.items():
        c = m["per_condition"]
        # condition 0 has no gust: both runs are the same run
        assert c["with_gust"][0] == c["without_gust"][0] and c["gust_part"][0] == 0.0
        assert c["gust_part"][1] > 1e-3 and c["with_gust"][1] != c["without_gust"][1]
        # pitch = manoeuvre + gust part sample by sample: the RMS of the sum is at most the sum of the RMS
        assert c["with_gust"][1] <= c["without_gust"][1] + c["gust_part"][1] + 1e-6
        assert m["gust_part"] == pytest.approx({"mean": np.mean(c["gust_part"]), "worst": max(c["gust_part"]),
                                                "rms": np.sqrt(np.mean(np.square(c["gust_part"])))}, rel=1e-12)
        assert 0 <= m["gust_part_vs_designs"] < 1 and m["gust_part_batch_spread"] > 0
    assert floor["step"]["ratio_to_step"] == {k: 1.0 for k in floor["ramp"]["ratio_to_step"]}
    ramp = floor["ramp"]
    assert ramp["ratio_to_step"]["with_gust_mean"] == pytest.approx(
        ramp["with_gust"]["mean"] / floor["step"]["with_gust"]["mean"])


def test_a_folder_that_is_no_tune_output_is_refused(tmp_path, capsys):
    assert steady_gust_floor.main([str(tmp_path)]) == 2
    assert "not a finished tune output" in capsys.readouterr().err
