"""The feedback loop: the paper's law evaluated naively diverges (docs/physics.md §4); the
implicit evaluation used by cervixmj is stable at every timestep we ship or test."""

import mujoco
import numpy as np
import pytest

from cervixmj import control, simulate, variants
from cervixmj.engine import Single
from cervixmj.laws.rate_feedback import ImplicitLaw
from cervixmj.model import Arm
from cervixmj.params import Params, defaults


class Quarter:
    """The quarter model on its engine, driven by hand (no simulation loop)."""

    def __init__(self, p: Params, scenario: str = "pin"):
        self.p, self.model = p, variants.get("quarter").build(p)
        self.engine, self.arm = Single([self.model]), Arm.find(self.model)
        c1, c2 = control.controlled(scenario)
        self.g1, self.g2 = p.pin_gain * c1, p.slide_gain * c2

    def set_inputs(self, t: float) -> None:
        self.engine.ctrl[0, self.model.actuator("tip_traction").id] = 0.25 * control.traction_N(self.p, t)

    def rate(self) -> float:
        return float(self.engine.qvel[0, self.arm.p1] * control.M_PER_S_TO_CM_PER_H)

    def set_springs(self, e: float) -> None:
        self.model.jnt_stiffness[[self.arm.jnt_r1, self.arm.jnt_p1]] = self.g1 * e, self.g2 * e

    def probe(self, e: np.ndarray, ids: np.ndarray) -> np.ndarray:
        self.set_springs(float(e[0, 0]))
        self.engine.step(ids)
        return np.array([[self.rate()]])

    def save(self) -> None:
        self.engine.save(np.ones(1, dtype=bool))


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
    engine = simulate(defaults("quarter").replace(timestep_s=dt), "pin")
    t = engine["time_s"]
    mid = (t > 3600) & (t < engine.summary["end_time_h"] * 3600 - 3600)
    err = engine["dilation_rate_cm_per_h"][mid] - engine["desired_rate_cm_per_h"][mid]
    assert np.abs(err).max() < 0.01
    k = engine["k1_Nm_per_rad"][mid]
    # No step-to-step oscillation in the spring constant.
    assert np.abs(np.diff(k, 2)).max() < 1e-3 * k.max()


def test_loop_gain_matches_physics_notes():
    """§4: the per-step loop gain is about G1 * 3.6e5 * l * theta * sin(theta) / B1."""
    p = defaults("quarter")
    sim = Quarter(p)
    law = ImplicitLaw(1)
    for n in range(1, 1441):  # 4 h at 10 s
        t = n * p.timestep_s
        sim.set_inputs(t)
        sim.save()
        law.solve(sim.probe, control.desired_radius_rate_cm_per_h(p, t))
    theta = sim.engine.data.qpos[sim.arm.r1]
    predicted = p.pin_gain * 3.6e5 * p.wall_thickness_m * theta * np.sin(theta) / p.pin_damping
    measured = -(law.jac[0, 0, 0] + 1.0)  # secant slope of g(e) = r(e) - r_d - e
    assert measured == pytest.approx(predicted, rel=0.05)
    assert measured > 1000  # why the explicit loop cannot work


def test_residual_within_tolerance():
    """Every accepted step obeys the law to the stated tolerance."""
    p = defaults("quarter")
    sim = Quarter(p, "both")
    law = ImplicitLaw(1)
    for n in range(1, 721):
        t = n * p.timestep_s
        sim.set_inputs(t)
        sim.save()
        desired = control.desired_radius_rate_cm_per_h(p, t)
        e, failed = law.solve(sim.probe, desired)
        g = sim.rate() - desired - e[0, 0]
        assert not failed.any()
        assert abs(g) <= law.tol or (e[0, 0] == 0.0 and g < 0.0)


@pytest.mark.parametrize("nsim", [1, 3])
def test_law_takes_the_stiff_side_of_a_jump_and_counts_it(nsim):
    """A rate that jumps down at e = 0.5 (a contact event inside the step) has no root; the
    law closes its bracket on the jump and keeps the side where the rate obeys the bound."""
    law = ImplicitLaw(1, nsim=nsim)

    def probe(e, ids):
        return np.where(e < 0.5, 1.0, 0.0)

    e, failed = law.solve(probe, 0.2)
    assert not failed.any()
    np.testing.assert_allclose(e, 0.5, rtol=1e-9)
    assert (e >= 0.5).all()  # the stiff side: g < 0 there
    assert (law.discontinuities == 1).all()


def test_law_solves_a_smooth_root_without_counting_a_jump():
    law = ImplicitLaw(1, nsim=2)
    e, failed = law.solve(lambda e, ids: 1.0 - 3.0 * e, np.array([0.2, 0.4]))
    np.testing.assert_allclose(e[:, 0], [0.2, 0.15], atol=1e-6)  # 1 - 3e - d - e = 0
    assert not failed.any() and (law.discontinuities == 0).all()


@pytest.mark.parametrize("model,changes", [("quarter", {"max_time_h": 3.0}),
                                           ("full", {"controller": "shared", "max_time_h": 3.0}),
                                           ("full", {"max_time_h": 3.0})])
def test_scalar_path_is_the_vectorised_iteration_bit_for_bit(monkeypatch, model, changes):
    """One e of one induction runs in plain floats, and one induction's coupled arms without
    the batch's masks (benchmarks/bench_law.py: faster); each must be the same iteration,
    not an approximation of it."""
    p = defaults(model).replace(**changes)
    fast = simulate(p, "both", model)
    monkeypatch.setattr(ImplicitLaw, "scalar_path", False)
    slow = simulate(p, "both", model)
    for name in fast.columns:
        assert np.array_equal(fast[name], slow[name]), name
    assert fast.summary["max_k1_Nm_per_rad"] == slow.summary["max_k1_Nm_per_rad"]
    assert fast.summary["controller_probes_per_step"] == slow.summary["controller_probes_per_step"]
