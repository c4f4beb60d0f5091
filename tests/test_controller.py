"""The feedback loop: the paper's law evaluated naively diverges (docs/physics.md §4); the
implicit evaluation used by cervixmj is stable at every timestep we ship or test."""

import mujoco
import numpy as np
import pytest
from conftest import Quarter

from cervixmj import control, simulate
from cervixmj.induction import Induction
from cervixmj.laws import Observation, rate_feedback
from cervixmj.laws.rate_feedback import C, PerArm
from cervixmj.params import Params, defaults


def run_naive(p: Params, hours: float) -> np.ndarray:
    """K = G e with e measured at the start of each step: the explicit loop."""
    sim = Quarter(p)
    errors = []
    for n in range(1, int(hours * 3600 / p.timestep_s) + 1):
        t = n * p.timestep_s
        sim.set_inputs(t)
        desired = control.desired_radius_rate_cm_per_h(p, t)
        e = sim.rate() - control.desired_radius_rate_cm_per_h(p, t - p.timestep_s)
        sim.set_springs(max(e, 0.0))
        mujoco.mj_step(sim.model, sim.engine.data)
        errors.append(sim.rate() - desired)
    return np.array(errors)


@pytest.mark.parametrize("dt", [1.0, 10.0])
def test_naive_explicit_law_fails_to_track(dt):
    errors = run_naive(defaults("quarter").replace(timestep_s=dt), hours=1.5)
    late = errors[int(len(errors) * 2 / 3):]
    # It never settles: a limit cycle between stalled and free opening, the error swinging
    # by more than the 0.346 cm/h set point itself and changing sign step after step.
    # (The clamp K >= 0 bounds it: the free opening is the worst case.)
    assert np.abs(late).max() > 0.346
    assert np.count_nonzero(np.diff(np.sign(late))) > len(late) / 2


@pytest.mark.parametrize("dt", [2.0, 10.0, 30.0])
def test_implicit_law_tracks_at_every_timestep(dt):
    engine = simulate(Induction(defaults("quarter").replace(timestep_s=dt), "pin"))
    t = engine["time_s"]
    mid = (t > 3600) & (t < engine.summary["end_time_h"] * 3600 - 3600)
    err = engine["dilation_rate_cm_per_h"][mid] - engine["desired_rate_cm_per_h"][mid]
    assert np.abs(err).max() < 0.01
    k = engine["k1_Nm_per_rad"][mid]
    # No step-to-step oscillation in the spring constant.
    assert np.abs(np.diff(k, 2)).max() < 1e-3 * k.max()


def test_loop_gain_matches_physics_notes():
    """§4: the per-step loop gain is about G1 * 3.6e5 * l * theta * sin(theta) / B1: the law's
    damping on P1, carried back to R1 through the lever (l sin theta)^2, over B1."""
    p = defaults("quarter")
    sim = Quarter(p)
    sim.run_law("pin", 1440)  # 4 h at 10 s
    theta = sim.engine.data.qpos[sim.arm.r1]
    lever = p.wall_thickness_m * np.sin(theta)
    law_damping = sim.model.dof_damping[sim.arm.p1] - p.slide_damping
    predicted = p.pin_gain * 3.6e5 * p.wall_thickness_m * theta * np.sin(theta) / p.pin_damping
    assert law_damping * lever**2 / p.pin_damping == pytest.approx(predicted, rel=0.05)
    assert predicted > 1000  # why the explicit loop cannot work


def test_every_step_obeys_the_law_to_its_tolerance():
    """What MuJoCo applied in each accepted step (the law's damping and bias on P1) is the
    paper's force at the speed the step reached: -K1 theta on R1 through its lever, and
    -K2 p1, K = G max(e, 0), e measured at the end of the step, to 1e-6 cm/h in e (theta
    from P1 through the loop closure, as the law has it: the R1 angle itself differs by the
    closure's error, 7e-5 cm/h in e in the first minutes, when theta is small)."""
    p = defaults("quarter")
    sim = Quarter(p, "both")
    a, d, m = sim.arm, sim.engine.data, sim.model
    worst = []

    def check(law, k, theta0):
        v1, p1 = d.qvel[a.p1], d.qpos[a.p1]
        theta1 = np.arccos(1.0 - p1 / p.wall_thickness_m)
        applied = d.qfrc_applied[a.p1] - (m.dof_damping[a.p1] - p.slide_damping) * v1
        lever = p.wall_thickness_m * np.sin(theta0)
        paper = -(k[0, 0, 0] * theta1 / max(lever, 1e-12) + k[0, 0, 1] * p1)
        if k[0, 0].any():
            per_e = p.pin_gain * theta1 / lever + p.slide_gain * p1
            worst.append(abs(applied - paper) / per_e)
        else:
            assert applied == 0.0

    sim.run_law("both", 720, check)
    assert len(worst) > 600 and max(worst) <= 2e-6  # cm/h; theta1 vs theta(p1): second order


def on_off_state(q_rad: float, rate_cm_per_h: float, t: float = 3600.0) -> Observation:
    p1 = 0.0225 * (1 - np.cos(q_rad))
    return Observation(np.array([t]), np.array([10.0]), np.array([[[q_rad, p1, 0.0, -q_rad]]]),
                       np.array([[[0.0, rate_cm_per_h / C, 0.0, 0.0]]]), np.zeros((1, 1)), np.zeros((1, 0)))


@pytest.mark.parametrize("scalar", [True, False])
def test_an_arm_whose_clamp_flips_back_takes_the_soft_side_and_counts_it(monkeypatch, scalar):
    """A step whose end state contradicts both guesses (e > 0 with the spring off, e < 0 with
    it on: a contact coming or going inside the step) is taken clamped, K = 0, once counted."""
    monkeypatch.setattr(PerArm, "scalar_path", scalar)
    law = rate_feedback.LAW.start([defaults("quarter")], "pin", 1)
    ids, desired = np.ones(1, dtype=bool), float(law.desired_cm_per_h(np.array([3600.0]))[0])
    law.passive(on_off_state(0.3, 0.0), ids)
    k, redo = law.settle(on_off_state(0.3, desired + 0.1), ids)  # off, but e > 0: on
    assert redo[0] and law.arms_on()[0, 0]
    law.passive(on_off_state(0.3, 0.0), ids)
    k, redo = law.settle(on_off_state(0.3, desired - 0.1), ids)  # on, but e < 0: clamp again
    assert redo[0] and not law.arms_on()[0, 0]
    law.passive(on_off_state(0.3, 0.0), ids)
    k, redo = law.settle(on_off_state(0.3, desired + 0.1), ids)  # wrong again: the soft side
    assert not redo[0] and not law.arms_on()[0, 0] and (k == 0.0).all()
    assert law.discontinuities[0] == 1
    law.passive(on_off_state(0.3, 0.0, 3610.0), ids)  # the next step starts afresh
    k, redo = law.settle(on_off_state(0.3, desired + 0.1, 3610.0), ids)
    assert redo[0] and law.discontinuities[0] == 1


@pytest.mark.parametrize("model,changes", [("quarter", {"max_time_h": 3.0}),
                                           ("full", {"max_time_h": 3.0, "tissue_law": "rate_feedback"})])
def test_scalar_path_is_the_vectorised_law_bit_for_bit(monkeypatch, model, changes):
    """One induction's law runs in plain floats; it must be the same arithmetic as the
    batch's arrays, not an approximation of it."""
    p = defaults(model).replace(**changes)
    fast = simulate(Induction(p, "both", model))
    monkeypatch.setattr(PerArm, "scalar_path", False)
    slow = simulate(Induction(p, "both", model))
    for name in fast.columns:
        assert np.array_equal(fast[name], slow[name]), name
    assert fast.summary["max_k1_Nm_per_rad"] == slow.summary["max_k1_Nm_per_rad"]
    assert fast.summary["controller_probes_per_step"] == slow.summary["controller_probes_per_step"]


def test_one_mujoco_step_per_step_on_the_quarter_model():
    """The law is solved inside MuJoCo's step: a step is taken again only where an arm's
    clamp flips or the linearisation is off (issue: at most 1.05 steps a step)."""
    for scenario in ("pin", "slide", "both"):
        run = simulate(Induction(defaults("quarter"), scenario))
        assert run.summary["controller_probes_per_step"] <= 1.05, scenario


def test_the_shared_controller_is_the_per_arm_one_when_the_arms_move_alike():
    """Tip load: the four arms are alike, so one e on their mean rate is each arm's own e;
    the shared law (secant iterations, a step again per iterate) must find the same run."""
    p = defaults("full").replace(device="tip", max_time_h=4.0)
    per_arm = simulate(Induction(p, "pin", "full"))
    shared = simulate(Induction(p.replace(controller="shared"), "pin", "full"))
    np.testing.assert_allclose(shared["dilation_cm"], per_arm["dilation_cm"], atol=1e-4)
    np.testing.assert_allclose(shared["k1_Nm_per_rad"], per_arm["k1_Nm_per_rad"],
                               atol=2e-3 * per_arm["k1_Nm_per_rad"].max())
