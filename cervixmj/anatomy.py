"""The anatomy around the mechanism in a training video, built from a run's joint positions.

The cervix is a thick-walled tube skinned over the arms: its inner face follows each arm's
link line (the canal surface a balloon touches, whose width is ``dilation_cm``) down to the
internal os, then the canal runs straight to the external os, so the canal shortens as the
cervix effaces. Around it: the lower uterine segment (clear of the model's 75-degree
plates), the vaginal fornices and the upper vagina. Every surface is a mesh of the scene model (added
with MjSpec) whose vertices are rewritten and uploaded each frame: one upload per mesh
instead of one Python call per triangle. Sizes and their reasons: docs/rendering.md.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Sequence

import mujoco
import numpy as np

from cervixmj import kinematics

# Context sizes, as fractions of the cervix width R0 = l + s_init (docs/rendering.md).
PORTIO_RADIUS = 0.85  # outer radius of the closed cervix at the external os
#: The lower uterine segment: a bowl leaving the anchors at 40 degrees and rising to
#: vertical at 2.3 R0, everywhere outside the model's 75-degree plates, so that a balloon
#: touching them never shows through it.
UTERUS_START = math.radians(40.0)
UTERUS_RADIUS, UTERUS_TOP, UTERUS_THICKNESS = 2.3, 1.8, 0.25
FORNIX_ATTACH = 0.45  # where the vagina joins the portio, from the external os upwards
VAGINA_GAP = 0.45  # vaginal wall radius beyond the portio's
VAGINA_THICKNESS = 0.12
VAGINA_DEPTH = 0.7  # upper vagina drawn this far below the external os
# Points along each profile. The funnel, canal, portio, shoulder and the vaginal wall below
# the fornix are straight in (r, z) at every azimuth, so their ends alone give the same
# surface (each vertex costs upload time every frame); the curves need more.
N_FUNNEL, N_CANAL, N_LIP, N_PORTIO, N_UTERUS, N_FORNIX = 2, 2, 9, 2, 10, 10
N_AZIMUTH = 64  # around the whole canal (a cutaway draws half)
ATTACH_THETA = 0.6  # rad: the generic pose the meshes are compiled at (attach_theta)

#: rgba of each mesh (the cutaway section is lighter: cut tissue)
COLORS = {
    "cervix": (0.86, 0.52, 0.52, 1.0),
    "canal": (0.70, 0.33, 0.36, 1.0),
    "uterus": (0.66, 0.42, 0.47, 1.0),
    "vagina": (0.90, 0.64, 0.62, 1.0),
    "section_cervix": (0.96, 0.76, 0.70, 1.0),
    "section_uterus": (0.88, 0.64, 0.67, 1.0),
    "section_vagina": (0.99, 0.86, 0.82, 1.0),
    "covering": (0.86, 0.52, 0.52, 1.0),
    "covering_rim": (0.25, 0.05, 0.08, 1.0),
}
OPENING_RGBA = np.array(COLORS["covering_rim"], dtype=np.float32)
RIM_DEPTH_M = 0.0012  # the covering's dark rim: a band this deep under the opening's edge
#: outside cameras see the mechanism through the anatomy
SEE_THROUGH_ALPHA = {"cervix": 0.4, "canal": 0.55}
PREFIX = "anatomy_"  # of the meshes', materials' and geoms' names
SPECULAR = 0.15


def theta_field(theta: Sequence[float], phi: np.ndarray, first_azimuth: float = 0.0
                ) -> np.ndarray:
    """R1 angle at azimuths ``phi`` (rad): the trigonometric interpolation through n arms
    equally spaced from ``first_azimuth``, smooth and exact at every arm (one arm: constant)."""
    th = np.asarray(theta, dtype=float)
    n = th.size
    c = np.fft.rfft(th) / n
    x = np.asarray(phi) - first_azimuth
    out = np.full(x.shape, c[0].real)
    for k in range(1, len(c)):
        if 2 * k == n:  # the Nyquist term, real for real samples
            out += c[k].real * np.cos(k * x)
        else:
            out += 2.0 * (c[k] * np.exp(1j * k * x)).real
    return out


@dataclasses.dataclass(frozen=True)
class Sizes:
    """The run's cervix in metres: link (wall) length l, initial opening s0, canal length."""

    l: float
    s0: float
    length: float

    @property
    def width(self) -> float:
        return self.l + self.s0  # R0: the anchors' radius

    @classmethod
    def of(cls, p) -> Sizes:
        return cls(p.wall_thickness_m, p.initial_opening_m, p.cervix_length_cm / 100.0)


def attach_theta(sz: Sizes) -> float:
    """The R1 angle the meshes are compiled at: ATTACH_THETA, or less where the cervix
    would efface most of its canal away there (l sin(theta) near its length: a thick wall
    or a short canal), which leaves the canal's mesh no area, a mesh MuJoCo refuses ("mesh
    surface area is too small"). The canal keeps a quarter of its length at least; each
    frame rewrites the vertices anyway."""
    return min(ATTACH_THETA, math.asin(min(1.0, 0.75 * sz.length / sz.l)))


@functools.cache  # (every frame asks for the same few: made once, never written to)
def _ramp(n: int, start: float = 0.0, stop: float = 1.0) -> np.ndarray:
    u = np.linspace(start, stop, n)
    u.flags.writeable = False
    return u


def _lerp(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    """n points from a to b (each (m, 2)), as (m, n, 2)."""
    u = _ramp(n)[None, :, None]
    return a[:, None, :] * (1.0 - u) + b[:, None, :] * u


def _pair(r, z) -> np.ndarray:
    r, z = np.asarray(r, float), np.asarray(z, float)
    out = np.empty(np.broadcast_shapes(r.shape, z.shape) + (2,))
    out[..., 0], out[..., 1] = r, z
    return out


def profiles(sz: Sizes, th: np.ndarray) -> dict[str, np.ndarray]:
    """Section curves (radius, z) of every surface at the R1 angles ``th`` (m,): each
    (m, points, 2), ordered so that the tangent turned clockwise points out of the tissue."""
    R0, m = sz.width, th.size
    r = kinematics.opening_radius(th, sz.l, sz.s0)
    e = kinematics.effacement(th, sz.l)
    z_ext = -np.maximum(sz.length, e)  # the canal has shortened to nothing once e > length
    outer = np.sqrt((PORTIO_RADIUS * R0) ** 2 + r ** 2)  # the wall's section kept as it opens
    anchor = _pair(np.full(m, R0), 0.0)
    tip = _pair(r, -e)
    exit_inner, exit_outer = _pair(r, z_ext), _pair(outer, z_ext)
    # The uterine bowl: a quadratic Bezier, tangent to 40 degrees at the anchors and to
    # vertical at its top; its wall's outer foot is where the portio ends.
    wide, top = UTERUS_RADIUS * R0, UTERUS_TOP * R0
    corner = np.array([wide, (wide - R0) * math.tan(UTERUS_START)])
    u = _ramp(N_UTERUS)[None, :, None]
    uterus = ((1 - u) ** 2 * anchor[:, None] + 2 * u * (1 - u) * corner
              + u ** 2 * np.array([wide, top]))
    uterus_outer = _offset(uterus, UTERUS_THICKNESS * R0, grow=False)
    base = uterus_outer[:, 0]
    # The external os's lip: half an ellipse under the wall, tangent to canal and portio.
    t = _ramp(N_LIP, math.pi, 2.0 * math.pi)[None, :]
    half = (outer - r)[:, None] / 2.0
    depth = np.minimum(0.6 * half, 0.25 * R0)
    lip = _pair((r[:, None] + half) + half * np.cos(t), z_ext[:, None] + depth * np.sin(t))
    # The vagina: from the portio up over the fornix, then down as the vaginal wall.
    attach = exit_outer + FORNIX_ATTACH * (base - exit_outer)
    wall_r = outer + VAGINA_GAP * R0
    bend = _pair(wall_r, attach[:, 1] - 0.35 * R0)
    s = _ramp(N_FORNIX)[None, :, None]
    c1 = attach + R0 * np.array([0.25, 0.45])
    c2 = bend + R0 * np.array([0.0, 0.5])
    fornix = ((1 - s) ** 3 * attach[:, None] + 3 * (1 - s) ** 2 * s * c1[:, None]
              + 3 * (1 - s) * s ** 2 * c2[:, None] + s ** 3 * bend[:, None])
    vagina = np.concatenate(
        [fornix, _lerp(bend, _pair(wall_r, z_ext - VAGINA_DEPTH * R0), 2)[:, 1:]], axis=1)
    # (the vaginal wall's tissue lies against the clockwise-turned tangent: outwards)
    return {
        "funnel": _lerp(anchor, tip, N_FUNNEL),
        "canal": _lerp(tip, exit_inner, N_CANAL),
        "lip": lip,
        "portio": _lerp(exit_outer, base, N_PORTIO),
        "shoulder": _lerp(base, anchor, 2),  # under the uterine wall; closes the tube's top
        "rim": _lerp(tip, tip - np.array([0.0, RIM_DEPTH_M]), 2),
        "uterus_inner": uterus,
        "uterus_outer": uterus_outer,
        "vagina_inner": vagina,
        "vagina_outer": _offset(vagina, -VAGINA_THICKNESS * R0, grow=True),
    }


def _offset(curve: np.ndarray, thickness: float, grow: bool) -> np.ndarray:
    """The curve moved by ``thickness`` along its clockwise-turned tangent (negative:
    against it); ``grow``: from nothing at its start (the vagina, where it joins the portio,
    so that the two walls' sections never overlap)."""
    d = np.gradient(curve, axis=1)
    n = np.stack([d[..., 1], -d[..., 0]], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    ramp = np.clip(np.arange(curve.shape[1]) / 3.0, 0.0, 1.0) if grow else np.ones(curve.shape[1])
    return curve + thickness * ramp[None, :, None] * n


#: each mesh: its surfaces (profile name, whether its normals are flipped to face out)
MESHES = {
    "cervix": (("funnel", False), ("lip", False), ("portio", False), ("shoulder", False)),
    "canal": (("canal", False),),
    "uterus": (("uterus_inner", True), ("uterus_outer", False)),
    "vagina": (("vagina_inner", False), ("vagina_outer", True)),
}
#: without the anatomy: the thin covering through the arms alone, its opening's edge dark;
#: both faces of each (MuJoCo culls a mesh's back faces), as it is seen from above and below
COVERING = {"covering": (("funnel", False), ("funnel", True)),
            "covering_rim": (("rim", False), ("rim", True))}
#: the cutaway's section: the closed cervix wall (fanned) and two thin walls (strips)
WALL_POLYGON = ("funnel", "canal", "lip", "portio")
STRIPS = {"section_uterus": ("uterus_inner", "uterus_outer"),
          "section_vagina": ("vagina_inner", "vagina_outer")}
SECTIONS = ("section_cervix", *STRIPS)
#: meshes that do not move with the arms (drawn as compiled)
STATIC = ("uterus", "section_uterus")


@functools.cache  # a mesh's topology never changes: every frame asks for the same faces
def _grid_faces(n_phi: int, n_s: int, wrap: bool, flip: bool) -> np.ndarray:
    i = np.arange(n_phi if wrap else n_phi - 1)[:, None]
    k = np.arange(n_s - 1)[None, :]
    a, b = i * n_s + k, ((i + 1) % n_phi) * n_s + k
    c, d = b + 1, a + 1
    tri = np.concatenate([np.stack([a, b, c], -1), np.stack([a, c, d], -1)]).reshape(-1, 3)
    return tri[:, ::-1] if flip else tri


@dataclasses.dataclass(frozen=True)
class _Layout:
    """The meshes' surfaces side by side in one grid: their (profile, flipped) in order,
    each mesh's (name, column ranges, faces), each profile's first and last column, and
    the sign of each column's normals."""

    parts: list[tuple[str, bool]]
    meshes: list[tuple[str, list[tuple[int, int]], np.ndarray]]
    first: np.ndarray
    last: np.ndarray
    sign: np.ndarray


class Anatomy:
    """The anatomy's meshes in one scene: their fixed topology, and their vertices at any
    pose of the arms. ``facing`` (rad): the azimuth a cutaway camera looks from, whose half
    is left out and replaced by the section (context surfaces included); None draws the
    cervix alone, whole. ``whole=False``: only the thin covering through the arms (the
    mechanism view)."""

    def __init__(self, p, arm_azimuth_deg: Sequence[float], facing: float | None,
                 whole: bool = True):
        self.sizes = Sizes.of(p)
        if not whole:
            self.meshes = COVERING
        elif facing is None:  # from outside: the cervix alone, see-through
            self.meshes = {k: MESHES[k] for k in ("cervix", "canal")}
        else:
            self.meshes = MESHES
        self.sectioned = whole and facing is not None
        self.first_azimuth = math.radians(arm_azimuth_deg[0])
        self.facing = facing
        if facing is None:
            self.phi = 2.0 * math.pi * np.arange(N_AZIMUTH) / N_AZIMUTH
        else:  # the far half, from one cut to the other
            self.phi = facing + math.pi / 2.0 + math.pi * np.arange(N_AZIMUTH // 2 + 1) / (N_AZIMUTH // 2)
        self.wrap = facing is None
        self._ids: dict[str, tuple[int, int, int, int]] = {}
        self._last: tuple[tuple, dict[str, np.ndarray] | None] = ((), None)
        self._layouts: dict[bool, _Layout] = {}

    # -- geometry --------------------------------------------------------------------------
    def surfaces(self, theta: Sequence[float], moving_only: bool = False
                 ) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Every mesh (``moving_only``: those that move with the arms) in world coordinates
        at the arms' R1 angles ``theta``: name -> (vertices (n, 3), unit normals (n, 3),
        faces (f, 3))."""
        th = theta_field(theta, self.phi, self.first_azimuth)
        prof = profiles(self.sizes, th)
        self._last = (tuple(theta), prof)  # (the labels' landmarks lie on a cut: reused)
        layout = self._layout(prof, moving_only)
        # Every surface's profile side by side: one revolve and one normal computation for
        # all of them (a frame's arrays are small; numpy's per-call cost is most of it).
        grid = np.concatenate([prof[key] for key, _ in layout.parts], axis=1)
        pts = _revolved(grid, np.cos(self.phi)[:, None], np.sin(self.phi)[:, None])
        norms = self._normals(pts, layout)
        out = {}
        for name, columns, faces in layout.meshes:
            out[name] = (np.concatenate([pts[:, a:b].reshape(-1, 3) for a, b in columns]),
                         np.concatenate([norms[:, a:b].reshape(-1, 3) for a, b in columns]),
                         faces)
        if self.sectioned:
            out.update(self._sections(prof, moving_only))
        return out

    def _layout(self, prof: dict[str, np.ndarray], moving_only: bool) -> _Layout:
        """Where each surface lies in the side-by-side grid, and each mesh's faces (its
        topology never changes: made once)."""
        if moving_only not in self._layouts:
            parts, meshes, column = [], [], 0
            for name, surfaces in self.meshes.items():
                if moving_only and name in STATIC:
                    continue
                columns, faces, base = [], [], 0
                for key, flip in surfaces:
                    n_phi, n_s = prof[key].shape[:2]
                    parts.append((key, flip))
                    columns.append((column, column + n_s))
                    faces.append(base + _grid_faces(n_phi, n_s, self.wrap, flip))
                    column, base = column + n_s, base + n_phi * n_s
                faces = np.concatenate(faces)
                faces.flags.writeable = False
                meshes.append((name, columns, faces))
            spans = [c for _, columns, _ in meshes for c in columns]
            sign = np.concatenate([np.full(b - a, -1.0 if flip else 1.0)
                                   for (a, b), (_, flip) in zip(spans, parts)])
            self._layouts[moving_only] = _Layout(
                parts, meshes, np.array([a for a, _ in spans]), np.array([b - 1 for _, b in spans]),
                sign[None, :, None])
        return self._layouts[moving_only]

    def _normals(self, pts: np.ndarray, layout: _Layout) -> np.ndarray:
        """Smooth normals of the revolved grids side by side (azimuth x along the profiles
        x 3), each surface's own: differences along a profile stop at its ends."""
        if self.wrap:
            d_phi = np.roll(pts, -1, axis=0) - np.roll(pts, 1, axis=0)
        else:
            d_phi = _difference(pts, 0)
        a, b = d_phi, _difference(pts, 1)
        first, last = layout.first, layout.last
        b[:, first] = pts[:, first + 1] - pts[:, first]  # one-sided at each profile's ends
        b[:, last] = pts[:, last] - pts[:, last - 1]
        n = np.empty_like(pts)  # a x b, written out: np.cross costs more on small grids
        n[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
        n[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
        n[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
        length = np.sqrt(np.einsum("...i,...i->...", n, n))[..., None]
        # where the profile has no length (a canal effaced away) any unit normal will do
        n = np.where(length > 1e-12, n / np.maximum(length, 1e-300), np.array([0.0, 0.0, 1.0]))
        return n * layout.sign  # (flipped surfaces' normals turned to face out)

    def _sections(self, prof: dict[str, np.ndarray], moving_only: bool
                  ) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """The cut faces at the two ends of the half drawn, facing the camera: the cervix
        wall (a convex polygon, fanned) and the thin walls (strips between their faces)."""
        toward = np.array([math.cos(self.facing), math.sin(self.facing), 0.0])
        out = {}
        for name in SECTIONS:
            if moving_only and name in STATIC:
                continue
            verts, faces, base = [], [], 0
            for j in (0, len(self.phi) - 1):
                if name in STRIPS:
                    a, b = (prof[k][j] for k in STRIPS[name])
                    pts2, tri = np.concatenate([a, b]), _strip(len(a))
                else:
                    pts2 = np.concatenate([prof[k][j] if i == 0 else prof[k][j][1:]
                                           for i, k in enumerate(WALL_POLYGON)])
                    tri = _fan(len(pts2))
                c, s = math.cos(self.phi[j]), math.sin(self.phi[j])
                pts = _revolved(pts2, c, s)
                # Wind every face towards the camera. In the cut's plane a face's normal is
                # D (sin phi, -cos phi, 0), D its (r, z) triangle's signed doubled area, so
                # the normal along ``toward`` is D sin(phi - facing).
                r, z = pts2[tri, 0], pts2[tri, 1]
                area = (r[:, 1] - r[:, 0]) * (z[:, 2] - z[:, 0]) - (z[:, 1] - z[:, 0]) * (r[:, 2] - r[:, 0])
                back = area * math.sin(self.phi[j] - self.facing) < 0.0
                verts.append(pts)
                faces.append(base + np.where(back[:, None], tri[:, ::-1], tri))
                base += len(pts)
            v = np.concatenate(verts)
            out[name] = (v, np.broadcast_to(toward, v.shape).copy(), np.concatenate(faces))
        return out

    def landmarks(self, theta: Sequence[float], azimuth: float) -> dict[str, np.ndarray]:
        """Points to label, on the canal wall at ``azimuth``: the internal os (the arm tip's
        edge) and the external os (the canal's exit)."""
        row, prof = self._cut_profile(theta, azimuth)
        if prof is None:
            row, prof = 0, profiles(self.sizes, theta_field(theta, np.array([azimuth]),
                                                            self.first_azimuth))
        c, s = math.cos(azimuth), math.sin(azimuth)
        return {name: np.array([pt[0] * c, pt[0] * s, pt[1]]) for name, pt in
                (("internal os", prof["canal"][row, 0]), ("external os", prof["canal"][row, -1]),
                 ("vaginal wall", prof["vagina_outer"][row, -1]))}

    def _cut_profile(self, theta: Sequence[float], azimuth: float
                     ) -> tuple[int, dict[str, np.ndarray] | None]:
        """The last frame's profiles and the row at ``azimuth``, if it is one of the
        cutaway's two cuts and the arms have not moved since (the sagittal labels' case)."""
        last_theta, prof = self._last
        if prof is None or self.wrap or last_theta != tuple(theta):
            return 0, None
        for row in (0, len(self.phi) - 1):
            if abs(math.remainder(self.phi[row] - azimuth, 2.0 * math.pi)) < 1e-9:
                return row, prof
        return 0, None

    # -- the scene model ---------------------------------------------------------------------
    def attach(self, spec: mujoco.MjSpec, see_through: bool) -> None:
        """Add the meshes (at a generic pose, so that no vertex coincides) and their geoms,
        visual only."""
        for name, (v, _, f) in self.surfaces(np.full(1, attach_theta(self.sizes))).items():
            mesh = spec.add_mesh(name=PREFIX + name, uservert=v.ravel().tolist(),
                                 userface=f.ravel().tolist())
            mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
            rgba = list(COLORS[name])
            if see_through:
                rgba[3] = SEE_THROUGH_ALPHA[name]
            # moist tissue, not plastic: less specular than MuJoCo's default material
            spec.add_material(name=PREFIX + name, rgba=rgba, specular=SPECULAR, shininess=0.3)
            spec.worldbody.add_geom(name=PREFIX + name, type=mujoco.mjtGeom.mjGEOM_MESH,
                                    meshname=PREFIX + name, contype=0, conaffinity=0, group=1,
                                    material=PREFIX + name)

    def bind(self, m: mujoco.MjModel) -> None:
        """Find the meshes in the compiled scene."""
        for name in (*self.meshes, *(SECTIONS if self.sectioned else ())):
            mid = m.mesh(PREFIX + name).id
            self._ids[name] = (mid, m.geom(PREFIX + name).id, int(m.mesh_vertadr[mid]),
                               int(m.mesh_normaladr[mid]))

    def update(self, m: mujoco.MjModel, d: mujoco.MjData, context: mujoco.MjrContext,
               theta: Sequence[float]) -> None:
        """Rewrite every moving mesh at ``theta`` in its geom's frame (the compiler moved
        each mesh to its own inertial frame) and upload it; the current GL context must be
        the renderer's. The uterine segment stays as compiled."""
        for name, (v, n, _) in self.surfaces(theta, moving_only=True).items():
            mid, gid, vadr, nadr = self._ids[name]
            rot = d.geom_xmat[gid].reshape(3, 3)
            m.mesh_vert[vadr:vadr + len(v)] = (v - d.geom_xpos[gid]) @ rot
            m.mesh_normal[nadr:nadr + len(n)] = n @ rot
            mujoco.mjr_uploadMesh(m, context, mid)


def _revolved(rz: np.ndarray, cos, sin) -> np.ndarray:
    """Points (radius, z) (..., 2) turned to the azimuth whose cosine and sine are given
    (broadcasting over the points' leading axes), as (..., 3); written into one array,
    which is cheaper than np.stack on arrays this small."""
    pts = np.empty(rz.shape[:-1] + (3,))
    np.multiply(rz[..., 0], cos, out=pts[..., 0])
    np.multiply(rz[..., 0], sin, out=pts[..., 1])
    pts[..., 2] = rz[..., 1]
    return pts


def _difference(a: np.ndarray, axis: int) -> np.ndarray:
    """Central differences along ``axis`` (0 or 1; one-sided at the ends), unscaled: only
    the direction of the tangents they give is used."""
    d = np.empty_like(a)
    if axis == 0:
        d[1:-1] = a[2:] - a[:-2]
        d[0], d[-1] = a[1] - a[0], a[-1] - a[-2]
    else:  # (np.moveaxis would cost as much as the differences on grids this small)
        d[:, 1:-1] = a[:, 2:] - a[:, :-2]
        d[:, 0], d[:, -1] = a[:, 1] - a[:, 0], a[:, -1] - a[:, -2]
    return d


@functools.cache
def _fan(n: int) -> np.ndarray:
    i = np.arange(1, n - 1)
    tri = np.stack([np.zeros_like(i), i, i + 1], axis=-1)
    tri.flags.writeable = False
    return tri


@functools.cache
def _strip(n: int) -> np.ndarray:
    """Faces between a curve's n points (0..n-1) and its twin's (n..2n-1)."""
    i = np.arange(n - 1)
    tri = np.concatenate([np.stack([i, i + 1, n + i + 1], -1), np.stack([i, n + i + 1, n + i], -1)])
    tri.flags.writeable = False
    return tri
