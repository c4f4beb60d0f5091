"""Closed-form kinematics of the quarter mechanism (Eq. 4 solved for theta = theta_R1).

Eq. 4's third row gives theta_R2 = -theta_R1; the first two then give
s_P1 = s_init + l (1 - cos theta) (opening radius) and s_P2 = l sin theta (effacement).
"""

from __future__ import annotations

import numpy as np


def opening_radius(theta: float | np.ndarray, l: float, s_init: float) -> float | np.ndarray:
    return s_init + l * (1.0 - np.cos(theta))


def effacement(theta: float | np.ndarray, l: float) -> float | np.ndarray:
    return l * np.sin(theta)


def eq4_residual(theta_r1: float, theta_r2: float, s_p1: float, s_p2: float,
                 l: float, s_init: float) -> np.ndarray:
    """The three rows of the paper's Eq. 4, exactly as printed; zero on the mechanism."""
    c1, s1 = np.cos(theta_r1), np.sin(theta_r1)
    c2, s2 = np.cos(theta_r2), np.sin(theta_r2)
    return np.array([
        c1 * s_init + c1 * l - l + s1 * s_p2 - s_p1 * c2,
        -s1 * s_init - s1 * l - s_p1 * s2 + c1 * s_p2,
        s1 * c2 + c1 * s2,
    ])


def p1_at_dilation(dilation_cm: float, s_init: float) -> float:
    """P1 (the opening radius less s_init, m) at a dilation (the os's diameter, cm): where a
    run reaches full dilation."""
    return dilation_cm / 200.0 - s_init


def os_lumen_radius(s_p1: float | np.ndarray, l: float, s_init: float, rim: float
                    ) -> float | np.ndarray:
    """The narrowest radius at the os of the full model, whose os edge is a rim of radius
    ``rim`` tangent to the link line at the tip (models/cervix_full.xml): the rim reaches
    rim (1 - sin theta) inside the opening radius s_p1 (0 with the canal upright, 0.01 cm
    at a 3.86 cm opening with the 0.5 cm rim)."""
    cos_theta = 1.0 - (np.asarray(s_p1) - s_init) / l
    return s_p1 - rim * (1.0 - np.sqrt(np.clip(1.0 - cos_theta**2, 0.0, 1.0)))
