"""The live form of the motor commands: the rate-feedback tissue law run on measured joint
states, as a phantom's motor controller would run it, one call per control period.

It runs the very law object the simulator runs (cervixmj/laws/rate_feedback.py), through
the same contract (cervixmj/laws/base.py): the simulator hands the law's damping and bias
to MuJoCo and steps; on hardware nothing can be stepped again, so the motors hold the
springs the law reads off the measured state (``LawRun.springs``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from cervixmj import kinematics, laws, variants
from cervixmj.induction import Induction
from cervixmj.laws.base import Observation
from cervixmj.parameter import ParameterError


@dataclasses.dataclass(frozen=True)
class Motor:
    """One motor of the phantom: the joint it drives and its SI units."""

    name: str  # the joint's name in the model: R1, P1 (quarter); R1_0, P1_0, ... (full)
    joint: str  # R1 (pin, anchor hinge) or P1 (lateral slide: the opening radius)
    arm: int
    position_unit: str  # rad or m
    effort_unit: str  # N m or N
    stiffness_unit: str  # N m/rad or N/m
    damping_unit: str  # N m s/rad or N s/m


def motors(model: str = variants.PAPER_MODEL) -> tuple[Motor, ...]:
    """The motors of a model, in the order of every motor vector here: arm 0 R1, arm 0 P1,
    arm 1 R1, arm 1 P1, ... (2 for the quarter model, 8 for the full one)."""
    out = []
    for k, suffix in enumerate(variants.get(model).arm_suffixes):
        out.append(Motor(f"R1{suffix}", "R1", k, "rad", "N m", "N m/rad", "N m s/rad"))
        out.append(Motor(f"P1{suffix}", "P1", k, "m", "N", "N/m", "N s/m"))
    return tuple(out)


class PhantomController:
    """The PD law that mimics each arm's spring and damper on its two motors:

        tau = -K(t) (q - q_ref) - B qdot

    with B the joint's damping (``pin_damping`` on R1, ``slide_damping`` on P1), q_ref = 0
    (the closed os: R1 at 0 rad, P1 at s_init) and K1 (R1), K2 (P1) from the rate-feedback
    law on the measured opening rate of each arm's P1. ``induction`` is the run the phantom
    plays, normally of an accelerated set (cervixmj.phantom.accelerate): the law's
    gains and set point are then already in compressed time. It is the rate-feedback law
    whatever ``tissue_law`` says (a schedule is replayed from motor_commands.csv instead).

    Vectors are in :func:`motors` order (arm 0 R1, arm 0 P1, arm 1 R1, ...): positions in
    rad / m as MuJoCo's qpos of those joints (P1: opening radius minus s_init), speeds in
    rad/s / m/s, efforts in N m / N. Call :meth:`step` once per control period
    (``period_s``), in time order.

    Why the measured rate and nothing more: the simulator solves the law implicitly, for the
    K whose step ends at the rate that K implies (docs/numerics.md); at the end of a step the
    state it reached therefore gives the same K when the law reads it explicitly, which is
    what this does (tests/test_phantom.py holds the two equal). On hardware nothing can be
    re-stepped, so the motors get the law evaluated on the last measured state.
    """

    def __init__(self, induction: Induction, control_rate_hz: float = 1000.0):
        if not (control_rate_hz > 0.0 and np.isfinite(control_rate_hz)):
            raise ParameterError(f"control_rate_hz = {control_rate_hz!r}: must be > 0")
        self.induction = induction
        params, scenario, model = induction.params, induction.scenario, induction.model
        self.params, self.scenario, self.model = params, scenario, model
        self.motors = motors(model)
        self.n_arms = len(self.motors) // 2
        self.period_s = 1.0 / control_rate_hz
        self._law = laws.get(laws.PAPER_LAW).start([params], scenario, self.n_arms)
        self._ids = np.ones(1, dtype=bool)
        #: B per motor: the dampers the motors replace
        self.damping = np.tile([params.pin_damping, params.slide_damping], self.n_arms)
        #: q_ref per motor: the springs' rest positions (springref 0 in the model)
        self.q_ref = np.zeros(2 * self.n_arms)
        #: K per motor of the last call (N m/rad on R1, N/m on P1)
        self.stiffness = np.zeros(2 * self.n_arms)
        #: the desired radius rate of the last call (cm/h of the run's own time)
        self.desired_cm_per_h = 0.0

    def impedance(self, measured_q: np.ndarray, measured_qdot: np.ndarray, t: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(stiffness, damping, q_ref) per motor at time ``t`` [s] for the measured state."""
        obs = self.observation(self._vector(measured_q, "measured_q"),
                               self._vector(measured_qdot, "measured_qdot"), t)
        self.desired_cm_per_h = float(self._law.desired_cm_per_h(obs.t_s)[0])
        self.stiffness = self._law.springs(obs)[0].reshape(-1).copy()  # K1, K2 of arm 0, ...
        return self.stiffness, self.damping, self.q_ref

    def observation(self, q: np.ndarray, qdot: np.ndarray, t: float) -> Observation:
        """The law's view of a measured state (motor order): each arm's P2 and R2, which no
        motor drives, follow from R1 through the loop closure (Eq. 4)."""
        theta, p1, omega = q[0::2], q[1::2], qdot[0::2]
        l = self.params.wall_thickness_m
        arm_q = np.stack([theta, p1, kinematics.effacement(theta, l), -theta], axis=-1)[None]
        arm_qdot = np.stack([omega, qdot[1::2], l * np.cos(theta) * omega, -omega], axis=-1)[None]
        zero = np.zeros((1, self.n_arms))
        return Observation(np.array([float(t)]), np.array([self.period_s]), arm_q, arm_qdot, zero,
                           np.zeros((1, 0)))

    def step(self, measured_q: np.ndarray, measured_qdot: np.ndarray, t: float) -> np.ndarray:
        """Efforts per motor (N m on R1, N on P1): tau = -K (q - q_ref) - B qdot."""
        q = self._vector(measured_q, "measured_q")
        qdot = self._vector(measured_qdot, "measured_qdot")
        k, b, q_ref = self.impedance(q, qdot, t)
        return -k * (q - q_ref) - b * qdot

    def _vector(self, x: np.ndarray, name: str) -> np.ndarray:
        v = np.asarray(x, dtype=float).reshape(-1)
        if v.shape != (2 * self.n_arms,):
            raise ValueError(f"{name}: expected {2 * self.n_arms} values (motor order "
                             f"{', '.join(m.name for m in self.motors)}), got {v.size}")
        return v
