"""Build MuJoCo models of the cervix from the MJCF files and a parameter set.

The XML in ``models/`` is the default variant and loads on its own; every other parameter
set is applied here with ``mujoco.MjSpec`` (never by editing XML text), so one code path
builds any variant. Joint names follow the paper: R1, P1, P2, R2 (suffixed per arm in the
full model).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import mujoco
import numpy as np

from cervixmj.params import Params

_PACKAGE_MODELS = Path(__file__).resolve().parent / "models"  # wheel installs
_REPO_MODELS = Path(__file__).resolve().parent.parent / "models"  # source checkouts
MODELS_DIR = _PACKAGE_MODELS if _PACKAGE_MODELS.is_dir() else _REPO_MODELS
QUARTER_XML = MODELS_DIR / "cervix_quarter.xml"
FULL_XML = MODELS_DIR / "cervix_full.xml"
N_ARMS = 4
WALL_HALF_WIDTH = 1.1  # x l: each arm's contact plate reaches past its neighbours' edges
UTERUS_INCLINE_DEG = 60.0  # lower uterine segment plates, from the horizontal
# The balloon starts resting on the closed inner os, 10 um into it, so that its contacts
# exist from the first step (a 10 s step from rest would otherwise carry it through).
BALLOON_GAP_M = -1e-5


@dataclasses.dataclass(frozen=True)
class Arm:
    """Addresses of one quarter arm's joints in a compiled model."""

    r1: int  # dof (= qpos) address of the pin joint at the anchor
    p1: int  # lateral slide: opening radius minus s_init
    p2: int  # axial slide: effacement
    r2: int  # pin joint at the inner os
    jnt_r1: int
    jnt_p1: int

    @classmethod
    def find(cls, model: mujoco.MjModel, suffix: str = "") -> Arm:
        def jnt(name: str) -> int:
            return model.joint(name + suffix).id

        def adr(name: str) -> int:
            return int(model.jnt_dofadr[jnt(name)])

        return cls(adr("R1"), adr("P1"), adr("P2"), adr("R2"), jnt("R1"), jnt("P1"))


def apply_arm(spec: mujoco.MjSpec, p: Params, suffix: str = "") -> None:
    """Set one arm's geometry, mass, damping and regularisation from the parameters.

    The arm's local frame has x pointing away from the canal axis; the anchor R1 sits at
    radius l + s_init and the link points back to the axis (Eq. 4).
    """
    l, s0, m = p.wall_thickness_m, p.initial_opening_m, p.arm_mass_kg
    arm = spec.body("arm" + suffix)
    arm.pos[0] = l + s0
    arm.ipos = [-l / 2.0, 0.0, 0.0]
    arm.mass = m
    j_zz = m * l**2 / 12.0  # Eq. 5: thin rod about its centre
    arm.inertia = [1e-3 * j_zz, j_zz, j_zz]
    spec.geom("link" + suffix).fromto = [0.0, 0.0, 0.0, -l, 0.0, 0.0]
    spec.site("arm_tip" + suffix).pos = [-l, 0.0, 0.0]
    spec.body("lateral" + suffix).pos[0] = s0
    spec.joint("R1" + suffix).damping[0] = p.pin_damping
    spec.joint("P1" + suffix).damping[0] = p.slide_damping
    # Regularisation (models/README.md): every joint gets the time constant
    # armature_time_s against the arm's damping; the sliders see it through the lever l.
    rot = p.armature_time_s * p.pin_damping
    for name, armature in (("R1", rot), ("R2", rot), ("P1", rot / l**2), ("P2", rot / l**2)):
        spec.joint(name + suffix).armature = armature


def _apply_options(spec: mujoco.MjSpec, p: Params) -> None:
    spec.option.timestep = p.timestep_s
    spec.option.gravity = [0.0, 0.0, -p.gravity_m_per_s2]


def quarter_spec(p: Params) -> mujoco.MjSpec:
    spec = mujoco.MjSpec.from_file(str(QUARTER_XML))
    apply_arm(spec, p)
    _apply_options(spec, p)
    return spec


def arm_suffixes() -> list[str]:
    return [f"_{k}" for k in range(N_ARMS)]


def full_spec(p: Params) -> mujoco.MjSpec:
    """The four-arm cervix with its balloon (or, in tip mode, without one)."""
    spec = mujoco.MjSpec.from_file(str(FULL_XML))
    l = p.wall_thickness_m
    for suffix in arm_suffixes():
        apply_arm(spec, p, suffix)
        wall = spec.geom("wall" + suffix)
        wall.pos = [-l / 2.0, 0.0, 0.0]
        wall.size = [l / 2.0, WALL_HALF_WIDTH * l, p.arm_radius_cm / 100.0]
        _place_uterus(spec.geom("uterus" + suffix), anchor_radius=l + p.initial_opening_m)
    _apply_options(spec, p)
    spec.geom("canal_axis").fromto[5] = -p.cervix_length_cm / 100.0
    for name in ("external_os", "catheter"):
        spec.site(name).pos[2] = -p.cervix_length_cm / 100.0
    if p.traction_mode == "tip":
        spec.delete(spec.sensor("balloon_contacts"))
        spec.delete(spec.actuator("traction"))
        spec.delete(spec.body("balloon"))
        return spec
    radial, axial = p.balloon_semi_axes_m
    geom = spec.geom("balloon")
    if p.balloon_shape == "sphere":
        geom.type = mujoco.mjtGeom.mjGEOM_SPHERE
        geom.size = [radial, 0.0, 0.0]
    else:
        geom.type = mujoco.mjtGeom.mjGEOM_ELLIPSOID
        geom.size = [radial, radial, axial]
    geom.mass = p.balloon_mass_kg
    if p.balloon_friction > 0.0:
        geom.condim = 3
        geom.friction = [p.balloon_friction, 0.0, 0.0]
    spec.body("balloon").pos = [0.0, 0.0, axial + p.arm_radius_cm / 100.0 + BALLOON_GAP_M]
    angle = np.radians(p.traction_angle_deg)
    spec.actuator("traction").gear = [np.sin(angle), 0.0, -np.cos(angle), 0.0, 0.0, 0.0]
    return spec


def _place_uterus(geom, anchor_radius: float) -> None:
    """Put a lower-uterine-segment plate's inner face on the line rising from the anchor."""
    phi = np.radians(UTERUS_INCLINE_DEG)
    half_length, _, half_thickness = geom.size
    up = np.array([np.cos(phi), 0.0, np.sin(phi)])  # along the plate, away from the os
    inward = np.array([-np.sin(phi), 0.0, np.cos(phi)])  # its face normal, towards the balloon
    geom.pos = np.array([anchor_radius, 0.0, 0.0]) + half_length * up - half_thickness * inward


def build(p: Params, model: str) -> mujoco.MjModel:
    if model == "quarter":
        return quarter_spec(p).compile()
    if model == "full":
        return full_spec(p).compile()
    raise ValueError(f"model {model!r}: must be quarter or full")
