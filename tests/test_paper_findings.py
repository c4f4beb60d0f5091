"""The paper's qualitative results (Smith 2013, Results and Figs. 4-6) on the defaults."""

import numpy as np
import pytest


def test_end_state_and_duration(default_runs):
    for scenario, (engine, _) in default_runs.items():
        s = engine.summary
        assert s["end_reason"] == "full_dilation", scenario  # 4.49 cm: the stop criterion
        assert abs(s["final_effacement_cm"] - 2.25) <= 0.01, scenario
        assert 6.5 <= s["end_time_h"] <= 7.0, scenario
        # On the way: the clinical rate integrated over the half-cosine ramp (whose mean delay
        # is half its length) gives the dilation at 6 h, before the slow last hour. The slide
        # spring alone cannot hold the start (its force grows like theta^2, so the os opens
        # ahead of the set point in the first half hour) and stays 0.09 cm ahead.
        at_6h = np.interp(6 * 3600, engine["time_s"], engine["dilation_cm"])
        lead = 0.09 if scenario == "slide" else 0.0
        assert at_6h == pytest.approx(0.692 * (6.0 - 0.25) + lead, abs=0.03), scenario


def test_plateau_rate(default_runs):
    for scenario, (engine, _) in default_runs.items():
        assert abs(engine.summary["plateau_rate_cm_per_h"] - 0.692) <= 0.01, scenario
        # And sample by sample over the middle half of the run, not just on average.
        t = engine["time_s"] / (engine.summary["end_time_h"] * 3600)
        mid = (t > 0.25) & (t < 0.75)
        assert np.abs(engine["dilation_rate_cm_per_h"][mid] - 0.692).max() <= 0.01, scenario


def test_spring_constant_ordering(default_runs):
    k = {s: (e.summary["max_k1_Nm_per_rad"], e.summary["max_k2_N_per_m"])
         for s, (e, _) in default_runs.items()}
    # Slide-only needs by far the largest spring.
    assert k["slide"][1] > 10 * k["both"][1]
    # Two springs give the lowest spring constants.
    assert k["both"][0] < k["pin"][0] and k["both"][1] < k["slide"][1]
    # Each scenario controls only its own springs.
    assert k["pin"][1] == 0.0 and k["slide"][0] == 0.0


def test_pin_only_tracks_nearly_as_well_as_both(default_runs):
    def rms_error(engine):
        t = engine["time_s"]
        sel = t < engine.summary["end_time_h"] * 3600 - 3600
        return np.sqrt(np.mean((engine["dilation_rate_cm_per_h"][sel]
                                - engine["desired_rate_cm_per_h"][sel]) ** 2))

    pin, both = rms_error(default_runs["pin"][0]), rms_error(default_runs["both"][0])
    assert pin <= 1.1 * both + 1e-3


def test_effacement_precedes_dilation(default_runs):
    engine = default_runs["pin"][0]
    # At a quarter of the way to full effacement the opening is still far smaller.
    i = np.searchsorted(engine["effacement_cm"], 2.25 / 4)
    assert engine["dilation_cm"][i] / 4.5 < 0.1
