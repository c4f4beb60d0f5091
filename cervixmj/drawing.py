"""Primitives added to a MuJoCo scene after ``update_scene``: triangles and capsules that
the simulated model does not hold (the tissue surface, a catheter). Shared by render.py
and the devices' own drawing."""

from __future__ import annotations

import mujoco
import numpy as np


def hours_minutes(seconds: float) -> str:
    """An induction time as the read-outs show it: h:mm."""
    minutes = int(round(seconds / 60.0))
    return f"{minutes // 60}:{minutes % 60:02d}"


def add_triangle(scene: mujoco.MjvScene, a, b, c, rgba) -> None:
    if scene.ngeom >= scene.maxgeom:
        return
    e1, e2 = b - a, c - a
    n = np.cross(e1, e2)
    norm = np.linalg.norm(n)
    if norm < 1e-12:
        return
    g = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_TRIANGLE, np.ones(3), a,
                        np.column_stack([e1, e2, n / norm]).ravel(), rgba)
    scene.ngeom += 1


def add_capsule(scene: mujoco.MjvScene, a, b, radius: float, rgba) -> None:
    if scene.ngeom >= scene.maxgeom:
        return
    g = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3),
                        np.eye(3).ravel(), rgba)
    mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_CAPSULE, radius, a, b)
    scene.ngeom += 1
