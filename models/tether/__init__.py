"""Slung-load tether model (tether.md): a drone-towed ring antenna on a lumped-parameter tether, MJX.

See models/tether/README.md for the geometry, the parameters, the metrics and the conditioning choices.
"""
from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pandas as pd

from sweep.model import Metric, ModelBase, Output, Param, ParamError, Program
from .backend import problem as backend_problem
from .build import Geometry, bridle_problem
from .options import (AntennaDrag, AttachAxes, Backend, Bridle, DragModel, Integrator, Jacobian, MatmulPrecision,
                      Solver, choices, option)
from .status import LABELS as STATUS_LABELS

TRACES = (
    Metric("t_s", "s", "time of the sample"),
    Metric("pitch_deg", "deg", "antenna pitch (ZYX, about y; > 0 tips the +x edge down)"),
    Metric("roll_deg", "deg", "antenna roll (ZYX, about x)"),
    Metric("yaw_deg", "deg", "antenna yaw (ZYX, about z)"),
    Metric("attach_speed_m_s", "m/s", "attachment-point (drone) velocity along x"),
    Metric("flight_ref_m_s", "m/s", "reference flight speed of the PID loop (flight_speed + schedule + speed profile, "
           "+ the swing feedback's correction with swing_feedback)"),
    Metric("wind_m_s", "m/s", "wind: air velocity along +x (wind_speed + schedule + gust)"),
    Metric("offset_x_m", "m", "antenna centre x minus attachment x"),
    Metric("offset_y_m", "m", "antenna centre y minus attachment y"),
    Metric("tension_n", "N", "magnitude of the force of the attachment on the tether (momentum balance)"),
    Metric("top_angle_deg", "deg", "angle of the top link from the vertical in the x-z plane (> 0 toward +x)"),
    Metric("energy_j", "J", "mechanical energy (kinetic + gravitational, all bodies, armature included)"),
    Metric("bridle_gap_mm", "mm", "largest gap of the connect equalities (bridle closure error)"),
)

METRICS = (
    Metric("pitch_final_deg", "deg", "mean pitch over the final window (the last final_window_s of the run)", better="zero"),
    Metric("roll_final_deg", "deg", "mean roll over the final window", better="zero"),
    Metric("yaw_final_deg", "deg", "mean yaw over the final window", better="zero"),
    Metric("pitch_overshoot_deg", "deg", "largest excursion of pitch past its final value, in the direction of "
           "travel from the initial pitch", better="smaller"),
    Metric("settling_time_s", "s", "time after which pitch stays within 0.5 deg of its final value; NaN if never",
           nan_ok=True, nan_means="never settles", better="smaller"),
    Metric("trail_offset_m", "m", "attachment x minus antenna x over the final window (> 0: antenna behind a "
           "drone flying along +x)", better="none"),
    Metric("lateral_offset_m", "m", "antenna y minus attachment y over the final window", better="zero"),
    Metric("tension_top_n", "N", "tension at the attachment point, mean over the final window", better="none"),
    Metric("top_angle_deg", "deg", "top-link angle from vertical (x-z plane), mean over the final window",
           better="none"),
    Metric("pitch_std_final_deg", "deg", "standard deviation of pitch over the final window", better="smaller"),
    Metric("bridle_gap_max_mm", "mm", "largest bridle closure error over the run", auxiliary=True, better="smaller"),
    Metric("diverged_at_s", "s", "time of the recorded sample at which a divergence test first tripped (the "
           "status names the test); NaN for a configuration that did not diverge", nan_ok=True, auxiliary=True,
           better="none"),
    Metric("antenna_x_m", "m", "final antenna centre relative to the attachment point, x", auxiliary=True,
           better="none"),
    Metric("antenna_y_m", "m", "final antenna centre relative to the attachment point, y", auxiliary=True,
           better="none"),
    Metric("antenna_z_m", "m", "final antenna centre relative to the attachment point, z", auxiliary=True,
           better="none"),
) + tuple(Metric(f"shape_{c}{i:02d}_m", "m", f"final main-tether point {i}/10 of its length, {c}, relative to "
                 "the attachment point", auxiliary=True, better="none") for i in range(11) for c in "xyz")

P = Param
PARAMS = (
    # ---- structure (static) ----
    P("n_links", "-", 28, "rigid links of the main tether", kind="int", static=True, low=1, high=200),
    P("branch_links", "-", 2, "rigid links per bridle branch", kind="int", static=True, low=1, high=50),
    P("n_branches", "-", 4, "bridle branches (>= 2)", kind="int", static=True, low=2, high=12),
    P("attach_radius_m", "m", 0.6, "radius of the branch attachment points on the antenna (<= "
      "antenna_r_out_m, < branch_length_m)", static=True, low=0.0, low_open=True, high=100.0),
    P("tether_length_m", "m", 5.0, "main tether length", static=True, low=0.0, low_open=True, high=100.0),
    P("branch_length_m", "m", 1.0, "length of each bridle branch", static=True, low=0.0, low_open=True, high=20.0),
    P("tether_diameter_m", "m", 0.003, "tether diameter", static=True, low=0.0, low_open=True, high=0.1),
    P("tether_mass_per_m", "kg/m", 0.01, "tether mass per metre", static=True, low=0.0, low_open=True, high=10.0),
    P("antenna_mass_kg", "kg", 2.4, "antenna (ring) mass", static=True, low=0.0, low_open=True, high=1000.0),
    P("antenna_r_out_m", "m", 1.2, "antenna ring outer radius (front area 2 Ro h, Re length, inertia)",
      static=True, low=0.0, low_open=True, high=100.0),
    P("antenna_r_in_m", "m", 1.1, "antenna ring inner radius (0: a disc; < antenna_r_out_m)", static=True,
      low=0.0, high=100.0),
    P("antenna_height_m", "m", 0.1, "antenna ring height (front area 2 Ro h, inertia)", static=True,
      low=0.0, low_open=True, high=10.0),
    P("drone_mass_kg", "kg", 5.0, "mass of the attachment body on the slide joint(s)", static=True,
      low=0.0, low_open=True, high=1000.0),
    P("attach_axes", "-", "x", "slide joints of the attachment point: 'x' or 'xyz'", kind="str",
      choices=choices(AttachAxes)),
    P("integrator", "-", "implicitfast", "MuJoCo integrator (both treat joint damping implicitly; RK4 is not offered: "
      "explicit damping on the armature-sized twist inertia diverges at any practical dt)", kind="str",
      choices=choices(Integrator)),
    P("solver", "-", "Newton", "constraint solver", kind="str", choices=choices(Solver)),
    P("solver_iterations", "-", 4, "constraint solver iterations (1 for reverse-mode gradients)", kind="int",
      static=True, low=1, high=100),
    P("ls_iterations", "-", 4, "line-search iterations", kind="int", static=True, low=1, high=100),
    P("eq_timeconst_s", "s", 0.002, "solref time constant of the bridle connect equalities (MuJoCo clamps it "
      "to >= 2 dt_s; the default is 2 dt_s at the default dt_s)", static=True, low=0.0, low_open=True, high=1.0),
    P("eq_dmax", "-", 0.999, "solimp impedance of the bridle connects (dmin = dmax); stiffer closes the gaps "
      "that tilt the ring, but lowers the joint damping the step stays stable at (see README)", static=True,
      low=0.0, low_open=True, high=0.9999),
    P("jacobian", "-", "dense", "MuJoCo opt.jacobian: 'dense' (default: the mass matrix of a chain is dense anyway; "
      "faster compile and run, see README), 'sparse', 'auto' (MJX: sparse from nv 60)", kind="str",
      choices=choices(Jacobian)),
    P("bridle", "-", "connect", "'connect': flexible branches closed by connect equalities; 'rigid': bridle + "
      "antenna one rigid body on a ball joint at the split point (no constraint rows; see README)", kind="str",
      choices=choices(Bridle)),
    P("matmul_precision", "-", "highest", "float32 matmul precision of the whole rollout: 'highest' (full "
      "float32; the default), 'high' (bf16x3 / TF32 where the platform offers it) or 'default' (the platform's: "
      "TF32 on NVIDIA GPUs, where the connect bridle diverges; see README)", kind="str",
      choices=choices(MatmulPrecision)),
    P("steps_per_iteration", "-", 1, "MuJoCo steps per iteration of the compiled inner loop (loop unrolling: "
      "speed only, the results are the same)", kind="int", static=True, low=1, high=50),
    P("backend", "-", "jax", "implementation of the MuJoCo step: 'jax' (MJX's JAX code; the default) or 'warp' "
      "(MuJoCo Warp through MJX: float32, no gradients, needs mujoco-mjx >= 3.17 and warp-lang; see README)",
      kind="str", choices=choices(Backend)),
    P("remat_steps", "-", False, "jax.checkpoint each MuJoCo step: reverse mode (sweep tune) keeps each step's input "
      "state and recomputes the step, not every intermediate of mjx.step (less compile time and memory; results "
      "equal; a forward-only program does not differentiate and gains nothing)", kind="bool", static=True),
    P("swing_feedback", "-", False, "close the swing-damping loop: the top link's swing angle and rate, measured at "
      "the attachment point, feed the reference flight speed (README, 'Swing-damping feedback'; off: the "
      "reference is the open-loop command alone)", kind="bool", static=True),
    P("sensor_delay_steps", "-", 0, "length of the swing sensor's delay line in MuJoCo steps: sensor_delay_s may "
      "be at most sensor_delay_steps dt_s (0: no delay line, sensor_delay_s = 0)", kind="int", static=True,
      low=0, high=1000),
    P("drag_model", "-", "paper", "tether drag law: 'paper' (xi = |cos theta|) or 'crossflow'", kind="str",
      choices=choices(DragModel)),
    P("antenna_drag", "-", "paper", "antenna drag law: 'paper' (front area 2 Ro h times |cos tilt|, Eq. 3 "
      "applied to the ring) or 'projected' (area the flow sees, edge + face)", kind="str",
      choices=choices(AntennaDrag)),
    P("dt_s", "s", 0.001, "time step", static=True, low=0.0, low_open=True, high=0.05),
    P("duration_s", "s", 60.0, "simulated time", static=True, low=0.0, low_open=True, high=1e5),
    P("record_dt_s", "s", 0.05, "interval of the recorded samples (a multiple of dt_s)", static=True,
      low=0.0, low_open=True, high=100.0),
    P("final_window_s", "s", 5.0, "window at the end over which final values are averaged", static=True,
      low=0.0, low_open=True, high=1e5),
    P("ext_force_pos", "-", 0.5, "where ext_force_n acts: fraction of the main tether from the top (link index "
      "floor(pos n_links))", static=True, low=0.0, high=1.0),
    # ---- traced ----
    P("damping", "N·m·s/rad", 20.0, "joint damping of every ball joint", low=0.0, high=1e4),
    P("stiffness", "N·m/rad", 0.0, "joint stiffness of every ball joint", low=0.0, high=1e5),
    P("armature", "kg·m²", 1e-4, "armature of every ball joint (float32 conditioning, see README)", low=0.0,
      high=1.0),
    P("wind_speed", "m/s", 0.0, "air velocity along +x (a headwind for forward flight is negative)",
      low=-100.0, high=100.0),
    P("gust_amplitude_m_per_s", "m/s", 0.0, "peak of the 1-cosine gust added to the wind along +x (README, "
      "'Gust'; 0: no gust)", low=-50.0, high=50.0),
    P("gust_onset_s", "s", 0.0, "time at which the gust starts", low=0.0, high=1e5),
    P("gust_duration_s", "s", 1.0, "length of the gust in time (the peak at gust_onset_s + gust_duration_s / 2)",
      low=0.0, low_open=True, high=1e4),
    P("flight_speed", "m/s", 0.0, "reference attachment velocity along +x", low=-100.0, high=100.0),
    P("schedule", "-", [[0.0, 0.0, 0.0]], "rows [t_s, flight_speed, wind_speed], sorted in t; piecewise-constant "
      "offsets ADDED to flight_speed and wind_speed from t_s on (zero before the first row)", kind="array"),
    P("speed_profile", "m/s", [0.0] * 8, "knots of the speed profile: offsets ADDED to the reference flight speed "
      "at t = i profile_duration_s / K (i = 0 .. K-1), a C1 cubic through them reaching 0 at profile_duration_s "
      "(README, 'Speed profile'); zeros: the step at t = 0", kind="array", shape=(None,), low=-100.0, high=100.0),
    P("profile_duration_s", "s", 5.0, "the speed profile's span: the reference reaches flight_speed (plus the "
      "schedule) at this time", low=0.0, low_open=True, high=1e4),
    P("swing_k_angle_m_per_s_per_rad", "m/s/rad", 0.0, "swing feedback: reference speed per radian of the top "
      "link's washed-out swing angle (> 0: fly toward the side the load swings to, which damps the swing; "
      "swing_feedback only)", low=-100.0, high=100.0),
    P("swing_k_rate_m_per_rad", "m/s/(rad/s)", 0.0, "swing feedback: reference speed per rad/s of the top link's "
      "swing rate (swing_feedback only)", low=-100.0, high=100.0),
    P("swing_washout_s", "s", 5.0, "time constant of the swing feedback's washout: the angle term acts on the "
      "angle minus its first-order low-pass of this time constant, so a steady trail angle does not change the "
      "final speed", low=0.0, low_open=True, high=1e4),
    P("swing_ref_max_m_per_s", "m/s", 2.0, "saturation of the swing feedback's reference correction: c_max "
      "tanh(c / c_max)", low=0.0, low_open=True, high=100.0),
    P("sensor_delay_s", "s", 0.0, "delay of the swing sensor (at most sensor_delay_steps dt_s)", low=0.0,
      high=10.0),
    P("sensor_lowpass_s", "s", 0.0, "time constant of the swing sensor's first-order low-pass (0: none)", low=0.0,
      high=10.0),
    P("init_pitch_deg", "deg", 5.0, "initial tilt of the whole hang about +y at the top joint (untrimmed)",
      low=-60.0, high=60.0),
    P("init_roll_deg", "deg", 0.0, "initial roll of the whole hang (ZYX, at the top joint)", low=-60.0, high=60.0),
    P("init_yaw_deg", "deg", 0.0, "initial yaw of the whole hang (ZYX, at the top joint)", low=-180.0, high=180.0),
    P("cd_tether", "-", 0.0, "fixed tether Cd (0: cylinder curve of Re)", low=0.0, high=10.0),
    P("cd_antenna", "-", 0.0, "fixed antenna Cd (0: cylinder curve of Re)", low=0.0, high=10.0),
    P("cf_tether", "-", 0.01, "tangential skin-friction coefficient (crossflow model)", low=0.0, high=1.0),
    P("tether_drag_scale", "-", 1.0, "multiplier of the tether drag (0 switches it off)", low=0.0, high=100.0),
    P("fin_area_m2", "m²", 0.06, "tail-fin area (flat vertical plate behind the ring; aerodynamic only)",
      low=0.0, high=10.0),
    P("fin_arm_m", "m", 1.35, "distance of the fin centre of pressure behind the ring centre", low=0.0, high=10.0),
    P("fin_lift_slope", "1/rad", 2.7, "fin normal-force slope at small incidence (2 pi / (1 + 2/AR), AR 1.5)",
      low=0.0, high=10.0),
    P("cd_fin", "-", 1.2, "fin cross-flow drag coefficient", low=0.0, high=5.0),
    P("air_density", "kg/m³", 1.225, "air density", low=0.0, high=10.0),
    P("air_viscosity", "m²/s", 1.5e-5, "kinematic viscosity of air", low=0.0, low_open=True, high=1.0),
    P("pid_kp", "N·s/m", 200.0, "PID proportional gain (velocity loop)", low=0.0, high=1e6),
    P("pid_ki", "N/m", 100.0, "PID integral gain", low=0.0, high=1e6),
    P("pid_kd", "N·s²/m", 0.0, "PID derivative gain (on the measured velocity)", low=0.0, high=1e4),
    P("pid_force_max_n", "N", 500.0, "PID force limit per axis", low=0.0, low_open=True, high=1e6),
    P("ext_force_n", "N", [0.0, 0.0, 0.0], "external force [fx, fy, fz] on the link at ext_force_pos",
      kind="array"),
    P("ext_force_t_s", "s", 0.0, "time from which ext_force_n acts", low=0.0),
)

STATIC_GEOM = tuple(f.name for f in dataclasses.fields(Geometry))   # the static params the MjModel is built from
_DEFAULTS = {p.name: p.default for p in PARAMS}
SWING_NUMBERS = ("swing_k_angle_m_per_s_per_rad", "swing_k_rate_m_per_rad", "swing_washout_s",
                 "swing_ref_max_m_per_s", "sensor_delay_s", "sensor_lowpass_s")   # the law's traced numbers
BRIDLE_FIELDS = ("attach_radius_m", "branch_length_m", "antenna_r_out_m", "antenna_r_in_m")  # bridle_problem's


def geometry(static) -> Geometry:
    """The Geometry of a set of static values; a field not given takes its Param default (the only defaults)."""
    return Geometry(**{k: static[k] if k in static else _DEFAULTS[k] for k in STATIC_GEOM})


def steps(static) -> tuple[int, int]:
    """(n_samples, decim) for duration_s, record_dt_s, dt_s."""
    dt, rec, dur = float(static["dt_s"]), float(static["record_dt_s"]), float(static["duration_s"])
    decim = max(1, int(round(rec / dt)))
    n_samples = max(1, int(math.ceil(dur / (decim * dt) - 1e-9)))
    return n_samples, decim


class Tether(ModelBase):
    name = "tether"
    figures_module = "figures"  # FIGURES in models/tether/figures.py: the short names studies may use
    description = "drone slung-load: ring antenna on a lumped-parameter tether with bridle, MJX"
    params = PARAMS
    metrics = METRICS
    traces = TRACES
    status_codes = {int(k): v for k, v in STATUS_LABELS.items()}
    time_trace = "t_s"

    def check(self, table) -> None:
        """The relations between fields (each field's own range is its Param's, checked before this), vectorised
        over the table: a million-row sweep is checked in under a second on a 2-core CPU. Each error names the first
        offending row."""
        col = self._column(table)
        backends = col("backend").to_numpy()
        for value in sorted(set(backends)):
            why = backend_problem(option(Backend, "backend", value))
            if why:
                raise ParamError("backend", value, why, f"row {table.index[int(np.argmax(backends == value))]}")
        bad = bridle_problem(*(col(k).to_numpy(float) for k in BRIDLE_FIELDS))
        if bad:
            i, name, value, reason = bad
            raise ParamError(name, value, reason, f"row {table.index[i]}")
        dt, rec = col("dt_s").to_numpy(float), col("record_dt_s").to_numpy(float)
        ratio = rec / dt
        bad = (rec < dt - 1e-12) | (np.abs(ratio - np.round(ratio)) > 1e-6)
        if bad.any():
            i = int(np.argmax(bad))
            raise ParamError("record_dt_s", rec[i].item(), f"record_dt_s must be a multiple of dt_s = {dt[i]}",
                             f"row {table.index[i]}")
        self._check_swing_feedback(table, col, dt)
        for k, check_one in (("schedule", self._schedule_problem), ("ext_force_n", self._force_problem)):
            values = col(k).to_numpy()
            # distinct values only: a sweep's rows share a few list objects, so the objects are told apart by
            # identity first (cheap) and only those are compared by value
            ids = np.fromiter(map(id, values), dtype=np.int64, count=len(values))
            seen = set()
            for i in np.sort(np.unique(ids, return_index=True)[1]):
                key = repr(values[i])
                if key in seen:
                    continue
                seen.add(key)
                why = check_one(values[i])
                if why:
                    raise ParamError(k, np.asarray(values[i], dtype=float).tolist(), why, f"row {table.index[i]}")

    @staticmethod
    def _check_swing_feedback(table, col, dt) -> None:
        """The sensor's delay fits its delay line; the law's numbers are given only where the law is on (else
        they would change nothing)."""
        delay, steps = col("sensor_delay_s").to_numpy(float), col("sensor_delay_steps").to_numpy(float)
        bad = delay > steps * dt * (1 + 1e-6) + 1e-12
        if bad.any():
            i = int(np.argmax(bad))
            raise ParamError("sensor_delay_s", delay[i].item(), f"must be in [0, sensor_delay_steps x dt_s] = [0, "
                             f"{steps[i] * dt[i]:g}] s (the delay line holds sensor_delay_steps = {int(steps[i])} "
                             f"steps; raise it)", f"row {table.index[i]}")
        on = col("swing_feedback").to_numpy().astype(bool)
        for k in SWING_NUMBERS:
            v = col(k).to_numpy(float)
            off = ~on & (v != _DEFAULTS[k])
            if off.any():
                i = int(np.argmax(off))
                raise ParamError(k, v[i].item(), f"acts only with swing_feedback = true (here false): set "
                                 f"swing_feedback = true or leave {k} at its default {_DEFAULTS[k]!r}",
                                 f"row {table.index[i]}")

    def tune_check(self, static, tuned) -> None:
        """A tune of the swing law's numbers needs the law on (tuned: the tuned parameters' names)."""
        on = bool(static.get("swing_feedback", _DEFAULTS["swing_feedback"]))
        for k in tuned:
            if k in SWING_NUMBERS and not on:
                raise ParamError(k, "tuned", "acts only with swing_feedback = true: set it in [fixed]")

    def _column(self, table):
        """col(name) -> the table's column, or the Param default on every row where the table has none."""
        return lambda k: (table[k] if k in table.columns else
                          pd.Series([self.param(k).default] * len(table), index=table.index))

    def plan_warnings(self, table) -> list[str]:
        col = self._column(table)
        out = []
        w, dur = col("final_window_s").astype(float), col("duration_s").astype(float)
        bad = w >= dur
        if bad.any():
            i = bad.idxmax()
            out.append(f"{int(bad.sum())} rows have final_window_s >= duration_s (row {i}: {w[i]} s >= {dur[i]} s): "
                       "every final metric then averages over the whole run, start transient included; "
                       "shorten final_window_s or lengthen duration_s")
        dt = col("dt_s").astype(float)
        soft = (col("bridle") == Bridle.CONNECT.value) & (dt > col("eq_timeconst_s").astype(float) / 2)
        if soft.any():
            i = soft.idxmax()
            out.append(f"{int(soft.sum())} connect-bridle rows have dt_s > eq_timeconst_s / 2 (row {i}: dt_s = {dt[i]}): "
                       "MuJoCo clamps the connect time constant to 2 dt_s, so the bridle is softer than asked")
        warp = col("backend") == Backend.WARP.value
        if warp.any():
            from . import backend
            from .build import build

            structures = {}
            for i in np.flatnonzero(warp.to_numpy()):
                static = {k: col(k).iloc[i] for k in STATIC_GEOM}
                structures.setdefault(json.dumps(static, sort_keys=True, default=str), static)
            for static in list(structures.values())[:16]:     # nv depends on the link counts and bridle only
                g = geometry(static)
                note = backend.warp_jacobian_note(build(g).mj.nv, g.jacobian.value)
                if note:
                    out.append(f"{int(warp.sum())} rows: {note}")
                    break
        late = (col("gust_amplitude_m_per_s").astype(float) != 0) & (col("gust_onset_s").astype(float) >= dur)
        if late.any():
            i = late.idxmax()
            out.append(f"{int(late.sum())} rows have a gust that starts at or after the end of the run (row {i}: "
                       f"gust_onset_s = {col('gust_onset_s')[i]} s >= duration_s = {dur[i]} s): they run without it")
        return out

    @staticmethod
    def _schedule_problem(v) -> str:
        s = np.asarray(v, dtype=float)
        if s.ndim != 2 or s.shape[1] != 3:
            return "schedule must be a list of [t_s, flight_speed, wind_speed] rows"
        if np.any(np.diff(s[:, 0]) < 0):
            return "schedule rows must be sorted by t_s"
        if np.any(s[:, 0] < 0):
            return "schedule times must be >= 0"
        return ""

    @staticmethod
    def _force_problem(v) -> str:
        return "" if np.asarray(v, dtype=float).shape == (3,) else "ext_force_n must be [fx, fy, fz]"

    tune_baseline_names = ("step", "ramp", "zv", "zvd")   # shaping.NAMES, without importing it
    # the steady objective's design outputs (sweep/tune/designs.py) store and draw, beside its channels, the
    # trace of each design's command and the trace of the condition it meets
    tune_command_trace = "flight_ref_m_s"
    tune_condition_trace = "wind_m_s"

    def tune_baselines(self, names, traced, simulate, channel: str):
        """The baseline speed commands of the steady objective (shaping.py): ({label: traced values},
        {measured free swing})."""
        from . import shaping

        return shaping.designs(names, traced, simulate, channel)

    @staticmethod
    def tune_base(traced) -> dict:
        """The traced values a steady tune with baselines is compiled with: an all-zero schedule padded to the
        baselines' shaping.SCHEDULE_ROWS rows of zeros (the same reference and wind at every time: every row
        adds 0), so that the shapers' staircases fit the tune's program."""
        from .shaping import SCHEDULE_ROWS

        sched = np.asarray(traced["schedule"])
        if sched.shape[0] < SCHEDULE_ROWS and not np.any(sched):
            traced = {**traced, "schedule": np.zeros((SCHEDULE_ROWS, 3), sched.dtype)}
        return traced

    @staticmethod
    def tune_design_limits(traces, traced) -> dict:
        """Per condition (traces [n, T]) what the steady designs' tables show of the PID's limits: the
        reference speed's peak |v_ref| (m/s), the P term's peak kp |v_ref - v| at the recorded samples (N) and
        the force limit pid_force_max_n (N; the P term alone above it saturates the loop)."""
        ref, v = np.asarray(traces["flight_ref_m_s"], float), np.asarray(traces["attach_speed_m_s"], float)
        n = ref.shape[0]
        return {"ref_speed_peak_m_per_s": np.max(np.abs(ref), -1),
                "pid_p_force_peak_n": float(traced["pid_kp"]) * np.max(np.abs(ref - v), -1),
                "pid_force_max_n_limit": np.full(n, float(traced["pid_force_max_n"]))}

    def build(self, static) -> Program:
        import jax                 # imported here: importing the model (to plan or check a study) stays cheap

        from . import backend

        static = {**{p.name: p.default for p in self.params if p.static}, **dict(static)}
        g = geometry(static)       # raises ParamError for a structure that cannot be built
        step_impl = option(Backend, "backend", static["backend"])
        backend.import_mjx(step_impl)
        from .build import build
        from .rollout import RolloutConfig, float_dtype, make_rollout

        if step_impl is Backend.WARP and float_dtype() == jax.numpy.float64:
            raise ParamError("backend", step_impl.value, backend.FLOAT64)
        if backend.problem(step_impl):
            raise ParamError("backend", step_impl.value, backend.problem(step_impl))
        b = build(g)
        if step_impl is Backend.WARP and backend.warp_jacobian_note(b.mj.nv, g.jacobian.value):
            import mujoco

            b.mj.opt.jacobian = mujoco.mjtJacobian.mjJAC_SPARSE
            b.info["jacobian"] = Jacobian.SPARSE.value
        n_samples, decim = steps(static)
        config = RolloutConfig(
            dt_s=float(g.dt_s), decim=decim, n_samples=n_samples, unroll=int(static["steps_per_iteration"]),
            remat=bool(static["remat_steps"]),
            drag_model=option(DragModel, "drag_model", static["drag_model"]),
            antenna_drag=option(AntennaDrag, "antenna_drag", static["antenna_drag"]),
            matmul_precision=option(MatmulPrecision, "matmul_precision", static["matmul_precision"]),
            final_window_s=float(static["final_window_s"]), fdt=float_dtype(), backend=step_impl,
            swing_feedback=bool(static["swing_feedback"]), delay_steps=int(static["sensor_delay_steps"]))
        ext_link = min(int(math.floor(float(static["ext_force_pos"]) * g.n_links)), g.n_links - 1)
        evaluate_raw, mx = make_rollout(b, config, ext_link)
        traced = self.traced_names

        def evaluate(traced_params, prepared):  # no prepare step: prepared is None
            p = {k: traced_params.get(k, _DEFAULTS[k]) for k in traced}
            metrics, status, tr = evaluate_raw(p)
            return Output(metrics=metrics, status=status, traces=tr)

        data_bytes = sum(int(np.prod(x.shape)) * 4 for x in jax.tree_util.tree_leaves(
            jax.eval_shape(lambda: backend.make_data(b.mj, mx, step_impl))))
        trace_bytes = n_samples * len(TRACES) * 4
        warp = step_impl is Backend.WARP
        return Program(evaluate=evaluate, bytes_per_config=int(12 * data_bytes + 2 * trace_bytes + 65536),
                       info={**b.info, "n_samples": n_samples, "decim": decim, "xml": b.xml,
                             **({"max_chunk_why": backend.WARP_MAX_CHUNK_WHY} if warp else {})},
                       max_chunk=backend.WARP_MAX_CHUNK if warp else None)


MODEL = Tether()
