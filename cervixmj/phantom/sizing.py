"""Motor sizing from an accelerated run: per motor the figures a catalogue asks for (peak,
99th-percentile and RMS torque or force, peak speed, peak mechanical power) and the encoder
resolution the rate controller needs to see 1 % of the desired rate within one control period.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from cervixmj import control
from cervixmj.params import Params
from cervixmj.phantom.motors import MotorSeries

NaN = float("nan")
#: the share of the desired rate the controller must resolve within one control period
RATE_RESOLUTION = 0.01


def encoder_resolution(p: Params, joint: str, control_rate_hz: float) -> float:
    """The position step [m on P1, rad on R1] the rate controller must resolve: 1 % of the
    desired radius rate's travel in one control period. On R1 the same radius rate turns the
    pin by ds / (l sin theta), least (most demanding) as theta reaches 90 degrees: ds / l."""
    rate_m_per_s = control.desired_radius_rate_cm_per_h(p, math.inf) / control.M_PER_S_TO_CM_PER_H
    travel = RATE_RESOLUTION * rate_m_per_s / control_rate_hz
    return travel if joint == "P1" else travel / p.wall_thickness_m


def table(s: MotorSeries, p: Params, time_scale: float, control_rate_hz: float) -> list[dict[str, Any]]:
    """One row per motor (:func:`cervixmj.phantom.motors` order); rotary rows fill the N m,
    rad columns, linear rows the N, m ones (the others are left empty)."""
    effort = s.effort
    dt = np.diff(s.time_s)
    rows = []
    for j, m in enumerate(s.motors):
        tau, v = effort[1:, j], s.qdot[1:, j]  # each step's effort and speed over that step
        peak = int(np.argmax(np.abs(tau)))
        rms = math.sqrt(float(np.sum(tau**2 * dt) / np.sum(dt)))
        p99 = float(np.percentile(np.abs(tau), 99.0))  # exceeded 1 % of the steps (a spike is not)
        res = encoder_resolution(p, m.joint, control_rate_hz)
        rotary = m.joint == "R1"
        row: dict[str, Any] = {
            "motor": m.name, "joint": m.joint, "arm": m.arm,
            "duration_s": p.max_time_h * 3600.0, "time_scale": time_scale,
            "peak_torque_Nm": float(abs(tau[peak])) if rotary else NaN,
            "p99_torque_Nm": p99 if rotary else NaN,
            "rms_torque_Nm": rms if rotary else NaN,
            "peak_speed_rad_per_s": float(np.abs(v).max()) if rotary else NaN,
            "peak_force_N": NaN if rotary else float(abs(tau[peak])),
            "p99_force_N": NaN if rotary else p99,
            "rms_force_N": NaN if rotary else rms,
            "peak_speed_m_per_s": NaN if rotary else float(np.abs(v).max()),
            "peak_power_W": float(np.abs(tau * v).max()),
            "peak_effort_time_s": float(s.time_s[1:][peak]),
            "peak_stiffness_Nm_per_rad": float(s.stiffness[:, j].max()) if rotary else NaN,
            "peak_stiffness_N_per_m": NaN if rotary else float(s.stiffness[:, j].max()),
            "damping_Nm_s_per_rad": float(s.damping[0, j]) if rotary else NaN,
            "damping_N_s_per_m": NaN if rotary else float(s.damping[0, j]),
            "encoder_resolution_rad": res if rotary else NaN,
            "encoder_counts_per_rev": 2.0 * math.pi / res if rotary else NaN,
            "encoder_resolution_m": NaN if rotary else res,
            "encoder_counts_per_mm": NaN if rotary else 1e-3 / res,
        }
        rows.append(row)
    return rows
