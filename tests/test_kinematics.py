"""Eq. 4 of the paper: closed-form solution, and the MuJoCo loop staying closed along a run."""

import mujoco
import numpy as np
import pytest

from cervixmj import kinematics, variants
from cervixmj.model import Arm


@pytest.mark.parametrize("l,s0", [(0.0225, 0.0), (0.03, 0.005)])
def test_closed_form_satisfies_eq4(l, s0):
    theta = np.linspace(0.0, np.pi / 2, 50)
    res = kinematics.eq4_residual(theta, -theta, kinematics.opening_radius(theta, l, s0),
                                  kinematics.effacement(theta, l), l, s0)
    assert np.abs(res).max() < 1e-15


def test_end_state_is_cervix_width_and_full_effacement():
    l = 0.0225
    assert 2 * kinematics.opening_radius(np.pi / 2, l, 0.0) == pytest.approx(0.045)
    assert kinematics.effacement(np.pi / 2, l) == pytest.approx(l)


def test_xml_loads_on_its_own_with_the_paper_joints():
    model = mujoco.MjModel.from_xml_path(str(variants.get("quarter").xml))
    assert [model.joint(i).name for i in range(model.njnt)] == ["R1", "P1", "P2", "R2"]
    assert model.nv - 3 == 1  # four coordinates, three closure rows (connect x/z + R2 = -R1)
    assert model.body("arm").mass == pytest.approx(0.027 / 4)
    assert model.dof_damping[Arm.find(model).r1] == 10.0


def test_closure_holds_along_every_run(default_runs):
    for scenario, (engine, _) in default_runs.items():
        # Eq. 4 rows 1-2, in cm, at every output sample of the whole run.
        assert engine["closure_error_cm"].max() < 1e-3, scenario
        theta = engine["theta_R1_rad"]
        np.testing.assert_allclose(
            engine["dilation_cm"], 200 * kinematics.opening_radius(theta, 0.0225, 0.0), atol=2e-3)
        # P2's own position (effacement_cm is l sin theta by definition, bounded by l)
        p2 = engine.qpos[:, engine_arm().p2]
        np.testing.assert_allclose(100 * p2, 100 * kinematics.effacement(theta, 0.0225), atol=2e-3)


def engine_arm() -> Arm:
    from cervixmj.params import defaults

    return Arm.find(variants.get("quarter").build(defaults("quarter")))


@pytest.mark.parametrize("sets", [{"timestep_s": 30.0}, {"timestep_s": 20.0, "pin_gain": 1e4},
                                  {"timestep_s": 30.0, "wall_thickness_cm": 0.1},
                                  {"timestep_s": 30.0, "initial_opening_cm": 1.0, "slide_gain": 0.0}])
def test_effacement_never_passes_the_wall_thickness(sets):
    """The loop closure is soft: at 30 s steps its 0.0084 cm error carried P2 to 2.2584 cm with
    l = 2.25 cm. The effacement is the arm's, l sin(theta): at most l, at every step size."""
    from cervixmj import simulate
    from cervixmj.induction import Induction
    from cervixmj.params import defaults

    p = defaults("quarter").replace(**sets)
    for scenario in ("pin", "both"):
        run = simulate(Induction(p, scenario))
        assert run["effacement_cm"].max() <= p.wall_thickness_cm * (1 + 1e-12), (sets, scenario)
        assert run.summary["final_effacement_cm"] <= p.wall_thickness_cm * (1 + 1e-12)
