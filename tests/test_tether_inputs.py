"""Bad input to the tether model: clear ParamErrors before any compute (no compile in this file)."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import dataclasses

from sweep_models.tether import MODEL, STATIC_GEOM, geometry
from sweep_models.tether.build import Geometry, build
from sweep_models.tether.options import Bridle, Integrator
from sweep.compute.batch import batched_program
from sweep.model import ParamError


def table(**over):
    row = {p.name: p.default for p in MODEL.params}
    row.update(over)
    return pd.DataFrame([row])


@pytest.mark.parametrize("name,value", [("n_links", 0), ("n_links", -3), ("dt_s", 0.0), ("dt_s", -1e-3),
                                        ("duration_s", 0.0), ("duration_s", -5.0), ("damping", -1.0),
                                        ("n_links", 2.5), ("drag_model", "stokes"), ("integrator", "leapfrog"),
                                        ("integrator", "RK4"), ("bridle", "none"), ("attach_axes", "xy"),
                                        ("antenna_drag", "flat"), ("antenna_r_out_m", 0.0),
                                        ("antenna_height_m", -0.1), ("antenna_r_in_m", -0.5)])
def test_param_bounds(name, value):
    with pytest.raises(ParamError) as e:
        MODEL.param(name).coerce(value)
    assert e.value.field_name == name


@pytest.mark.parametrize("r", [1.0, 1.5, 0.0])
def test_infeasible_bridle(r):
    with pytest.raises(ParamError) as e:
        MODEL.param("attach_radius_m").coerce(r)   # 0 is outside the Param's range (0, 100]
        MODEL.check(table(attach_radius_m=r))      # 1.0 and 1.5 do not fit the 1 m branches
    assert e.value.field_name == "attach_radius_m"
    assert "branch" in str(e.value) if r > 0 else "(0.0, 100.0]" in str(e.value)


def test_check_names_the_first_infeasible_row():
    t = pd.concat([table(), table(attach_radius_m=0.5), table(attach_radius_m=1.5), table(attach_radius_m=1.2)],
                  ignore_index=True)
    with pytest.raises(ParamError) as e:
        MODEL.check(t)
    assert (e.value.field_name, e.value.value, e.value.where) == ("attach_radius_m", 1.5, "row 2")


def test_infeasible_bridle_at_build():
    with pytest.raises(ParamError):
        batched_program(MODEL, dict(attach_radius_m=1.1, n_links=3, branch_links=1))


@pytest.mark.parametrize("over,field", [
    (dict(antenna_r_in_m=1.2), "antenna_r_in_m"),                      # inner radius not below the outer
    (dict(antenna_r_out_m=0.3, antenna_r_in_m=0.2), "attach_radius_m"),  # 0.6 m attachment off a 0.3 m ring
    (dict(antenna_r_in_m=-0.1), "antenna_r_in_m"),
    (dict(antenna_r_out_m=0.0), "antenna_r_out_m"),
    (dict(antenna_height_m=0.0), "antenna_height_m"),
])
def test_infeasible_antenna(over, field):
    """Each field's own range is its Param's (checked first, as a study's table is made); the relations between
    fields are check()'s."""
    with pytest.raises(ParamError) as e:
        for k, v in over.items():
            MODEL.param(k).coerce(v)
        MODEL.check(table(**over))
    assert e.value.field_name == field


def test_infeasible_antenna_at_build():
    with pytest.raises(ParamError) as e:
        batched_program(MODEL, dict(n_links=3, branch_links=1, antenna_r_out_m=0.5, antenna_r_in_m=0.4))
    assert e.value.field_name == "attach_radius_m"
    assert "antenna_r_out_m" in str(e.value)


def test_small_antenna_and_disc_are_feasible():
    MODEL.check(table(antenna_r_out_m=0.1, antenna_r_in_m=0.0, antenna_height_m=0.02, attach_radius_m=0.05))


def test_antenna_inertia_follows_geometry():
    g = geometry(dict(n_links=2, branch_links=1, n_branches=3, attach_radius_m=0.05, antenna_r_out_m=0.2,
                      antenna_r_in_m=0.0, antenna_height_m=0.04, antenna_mass_kg=1.0))
    b = build(g)
    # solid disc: Ixx = m (R^2/4 + h^2/12), Izz = m R^2 / 2
    np.testing.assert_allclose(b.mj.body_inertia[b.antenna_body], [0.04 / 4 + 0.0016 / 12] * 2 + [0.02],
                               rtol=1e-6)
    ia = geometry({}).antenna_inertia()     # the paper's ring: 1.59 / 3.18 kg m^2
    np.testing.assert_allclose(ia, [2.4 * ((1.44 + 1.21) / 4 + 0.01 / 12)] * 2 + [2.4 * (1.44 + 1.21) / 2])


def test_longer_branch_makes_radius_feasible():
    MODEL.check(table(attach_radius_m=1.0, branch_length_m=1.5))


def test_unsorted_schedule():
    with pytest.raises(ParamError) as e:
        MODEL.check(table(schedule=[[0.0, 1.0, 0.0], [20.0, 2.0, 0.0], [10.0, 3.0, 0.0]]))
    assert e.value.field_name == "schedule"
    assert "sorted" in str(e.value)


def test_schedule_shape():
    with pytest.raises(ParamError):
        MODEL.check(table(schedule=[[0.0, 1.0], [2.0, 3.0]]))


def test_record_dt_not_multiple():
    with pytest.raises(ParamError) as e:
        MODEL.check(table(dt_s=0.002, record_dt_s=0.005))
    assert e.value.field_name == "record_dt_s"


def test_a_three_point_schedule_passes():
    MODEL.check(table(schedule=[[0.0, 0.0, 0.0], [10.0, 2.0, 0.0], [10.0, 3.0, 0.0]]))


def test_declarations_complete():
    names = [p.name for p in MODEL.params]
    for n in ("n_links", "branch_links", "n_branches", "attach_radius_m", "damping", "stiffness", "wind_speed",
              "flight_speed", "duration_s", "dt_s", "drag_model", "cd_tether", "cd_antenna", "schedule"):
        assert n in names
    assert [m.name for m in MODEL.metrics if m.nan_ok] == ["settling_time_s", "diverged_at_s"]


def test_plan_warns_of_a_final_window_longer_than_the_run_and_a_softened_bridle():
    import pandas as pd

    ok = pd.DataFrame({"duration_s": [60.0], "dt_s": [0.001]})
    assert MODEL.plan_warnings(ok) == []
    w = MODEL.plan_warnings(pd.DataFrame({"duration_s": [3.0, 60.0], "dt_s": [0.001, 0.001]}))
    assert len(w) == 1 and "final_window_s" in w[0] and "row 0" in w[0]
    w = MODEL.plan_warnings(pd.DataFrame({"duration_s": [60.0], "dt_s": [0.005], "bridle": ["connect"]}))
    assert len(w) == 1 and "eq_timeconst_s" in w[0]
    assert MODEL.plan_warnings(pd.DataFrame({"duration_s": [60.0], "dt_s": [0.005], "bridle": ["rigid"]})) == []
    gusts = pd.DataFrame({"duration_s": [60.0, 60.0, 60.0], "dt_s": [0.001] * 3, "gust_onset_s": [10.0, 60.0, 70.0],
                          "gust_amplitude_m_per_s": [-2.0, -2.0, 0.0]})
    (w,) = MODEL.plan_warnings(gusts)        # the gust after the run (row 1); none where its amplitude is 0
    assert w.startswith("1 rows have a gust") and "row 1" in w and "gust_onset_s = 60.0 s" in w


def test_the_param_declarations_are_the_only_defaults_of_the_structure():
    """Geometry declares no defaults of its own (a second set once disagreed with the Params), every field is a
    static Param, and the choices arrive as enums."""
    assert all(f.default is dataclasses.MISSING for f in dataclasses.fields(Geometry))
    static = {p.name for p in MODEL.params if p.static}
    assert set(STATIC_GEOM) <= static
    g = geometry({"bridle": "rigid"})
    assert g.bridle is Bridle.RIGID and g.integrator is Integrator.IMPLICITFAST
    assert g.eq_timeconst_s == MODEL.param("eq_timeconst_s").default == 0.002
    assert g.eq_dmax == MODEL.param("eq_dmax").default == 0.999


@pytest.mark.parametrize("name,value", [("integrator", "RK4"), ("bridle", "none")])
def test_a_choice_outside_the_enum_is_a_param_error_at_build(name, value):
    """MODEL.build called directly (no study table): the conversion to the enum names the field and the choices."""
    s = {p.name: p.default for p in MODEL.params if p.static}
    s.update(n_links=3, branch_links=1, **{name: value})
    with pytest.raises(ParamError) as e:
        MODEL.build(s)
    assert e.value.field_name == name and str(list(MODEL.param(name).choices)) in str(e.value)
