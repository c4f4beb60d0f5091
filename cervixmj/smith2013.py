"""The Smith 2013 parameter set, value by value with where it comes from.

Smith JA (2013). A simplified cervix model in response to induction balloon in
pre-labour. Theoretical Biology and Medical Modelling 10:58. doi:10.1186/1742-4682-10-58

Keys carry their units in the name; :class:`cervixmj.params.Params` takes its defaults
from here, so every default a user sees can be traced to a line of the paper.
"""

CITATION = (
    "Smith JA (2013). A simplified cervix model in response to induction balloon in "
    "pre-labour. Theor Biol Med Model 10:58. doi:10.1186/1742-4682-10-58"
)

#: name -> (value, source in the paper)
VALUES: dict[str, tuple[float, str]] = {
    "wall_thickness_cm": (2.25, "Table 1; Main text: cervical width 4.5 cm, canal closed"),
    "initial_opening_cm": (0.0, "Table 1; Eq. 4: s_init = 0 in the simulations"),
    "cervix_mass_kg": (
        0.027,
        "Main text (uterine-density estimate). Table 1's 0.07 kg is a typo: its inertia "
        "2.9e-7 kg m^2 = m l^2/12 needs m = 0.027/4 kg",
    ),
    "pin_damping": (10.0, "Table 1: pin joint damping B1, N m s/rad"),
    "slide_damping": (10.0, "Table 1: sliding joint damping B2, N s/m"),
    "traction_total_N": (4.905, "Main text: 0.5 kg balloon traction, 0.25*0.5*9.81 per quarter"),
    "gravity_m_per_s2": (9.81, "Table 1: gravity -9.81 m/s^2, acting along the traction"),
    "traction_ramp_s": (1800.0, "Fig. 3: smooth ramp within the first half hour (shape not given)"),
    "rate_ramp_s": (1800.0, "Fig. 3: smooth ramp within the first half hour (shape not given)"),
    "target_dilation_rate_cm_per_h": (0.692, "Results: diameter rate; endnote b: radius rate controlled"),
    "pin_gain": (20.0, "Results: 20 N s/rad, per cm/h of radius-rate error"),
    "slide_gain": (1.0e5, "Results: 100000 N s/m^2, per cm/h of radius-rate error"),
    "max_time_h": (7.0, "Results: 6.5 h plateau + 0.5 h ramp"),
}

#: What the paper reports for its three scenarios (Abstract, Results, Figs. 4-6).
REPORTED: dict[str, dict[str, float]] = {
    "pin": {"final_dilation_cm": 4.5, "final_effacement_cm": 2.25, "end_time_h": 7.0,
            "plateau_rate_cm_per_h": 0.692, "max_k1_Nm_per_rad": 0.41, "max_k2_N_per_m": 0.0},
    "slide": {"final_dilation_cm": 4.5, "final_effacement_cm": 2.25, "end_time_h": 7.0,
              "plateau_rate_cm_per_h": 0.692, "max_k1_Nm_per_rad": 0.0, "max_k2_N_per_m": 23800.0},
    "both": {"final_dilation_cm": 4.5, "final_effacement_cm": 2.25, "end_time_h": 7.0,
             "plateau_rate_cm_per_h": 0.692, "max_k1_Nm_per_rad": 0.41, "max_k2_N_per_m": 2000.0},
}
