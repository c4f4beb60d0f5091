"""The deformable balloon in rings: ``balloon_segments`` axial cells, each level of the cage
with its own width, the water shared between them (cervixmj/devices/deformable_balloon.py).

With one segment the balloon is a spheroid: one width and one length for the whole of it.
A balloon caught in the os then squeezes all of it at once, and the lower uterine segment's
plates wedged an 80 mL balloon above the os for good. In rings, the part in the canal
narrows while the part above stays wide, and the water moves between them.

The cage is MuJoCo's trilinear interpolation grid of 2 x 2 x (S + 1) nodes (``cellcount``
1 1 S): level k's four corners share one radial slide (its width scale s_k), every level's
axial slide follows one stretch s_c of the length. The mesh is a latitude-longitude sphere,
its vertices interpolated in the grid: a vertex between levels k and k + 1 scales across by
(1 - u) s_k + u s_k+1, so the volume is s_c times a quadratic form of the s_k. MuJoCo's
equalities join two quantities, so the water is a tendon equality between the stretch and
the volume's first-order change, the "girth" T = sum g_k (s_k - 1), with g the volume's
gradient: s_c = (1 + T / 2)^-2 holds the volume exactly when every ring scales alike and to
second order in their differences; the binding measures the error from the mesh itself.

Expulsion: a spheroid is out once its centre, its widest section, passes the outer end of
the canal. A balloon in rings is not: its waist passes the os first, and the water moves into
the bulb above it, still in the canal and wider than the lumen. It is expelled once its
centre has passed the outer end of the canal and no section above the os (the arms' tips)
is wider than its section there
(:func:`section_at`), so that what is left in the canal narrows upwards and follows
freely. With the spheroid's criterion alone, an 80 mL balloon in 5 rings was released
(contacts off) with a 4.44 cm bulb above a 4.22 cm os, and sprang back through the rims.
"""

from __future__ import annotations

import math

import numpy as np

#: the mesh: latitude circles between the poles, and vertices on each
LATITUDES, LONGITUDES = 11, 16
#: the range of the girth T over which s_c = (1 + T / 2)^-2 is fitted (radial scale 0.6-1.3)
GIRTH_RANGE = (-0.8, 0.6)


def unit_sphere_mesh() -> tuple[np.ndarray, np.ndarray]:
    """Vertices (the centre first, then the poles and latitude circles) of a sphere holding
    the unit sphere's volume, and tetrahedra joining the centre to each surface triangle
    (outward)."""
    rows = [np.array([[0.0, 0.0, -1.0]])]
    for i in range(1, LATITUDES + 1):
        polar = math.pi * (1.0 - i / (LATITUDES + 1))  # from the south pole up
        azimuth = 2.0 * math.pi * (np.arange(LONGITUDES) + 0.5 * (i % 2)) / LONGITUDES
        rows.append(np.stack([math.sin(polar) * np.cos(azimuth), math.sin(polar) * np.sin(azimuth),
                              np.full(LONGITUDES, math.cos(polar))], axis=1))
    rows.append(np.array([[0.0, 0.0, 1.0]]))
    surface = np.concatenate(rows)
    south, north = 0, len(surface) - 1

    def ring(i: int, j: int) -> int:  # latitude circle i (0-based), longitude j
        return 1 + i * LONGITUDES + j % LONGITUDES

    triangles = [(south, ring(0, j + 1), ring(0, j)) for j in range(LONGITUDES)]
    for i in range(LATITUDES - 1):
        shift = i % 2  # odd circles are turned by half a step
        for j in range(LONGITUDES):
            a, b = ring(i, j), ring(i, j + 1)
            c, d = ring(i + 1, j + shift), ring(i + 1, j + 1 + shift)
            triangles += [(a, b, d), (a, d, c)] if shift == 0 else [(a, b, c), (b, d, c)]
    top = LATITUDES - 1
    triangles += [(north, ring(top, j), ring(top, j + 1)) for j in range(LONGITUDES)]
    vert = np.concatenate([np.zeros((1, 3)), surface])
    elem = np.array([(0, a + 1, b + 1, c + 1) for a, b, c in triangles])
    volume = tetra_volume(vert[None], elem)[0]
    return vert * (4.0 / 3.0 * math.pi / volume) ** (1.0 / 3.0), elem


def latitude_rows() -> list[np.ndarray]:
    """The flex's vertex indices (the centre at 0) of each latitude, the poles as rows of
    one, from the south pole up (the order of :func:`unit_sphere_mesh`)."""
    rings = [np.arange(2 + i * LONGITUDES, 2 + (i + 1) * LONGITUDES) for i in range(LATITUDES)]
    return [np.array([1]), *rings, np.array([2 + LATITUDES * LONGITUDES])]


def section_at(z_m: np.ndarray, diameter_m: np.ndarray, level_m: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """Per row of the latitudes' heights and diameters (rows x latitudes, from the south pole
    up) and a level per row: the balloon's diameter at that level, and how much wider its
    widest section above the level is (<= 0: what is above narrows upwards; once the balloon
    is all below, minus its widest section: finite, for the log and the files)."""
    above = z_m > level_m[:, None]
    rows = np.arange(z_m.shape[0])
    first = np.argmax(above, axis=1)  # the lowest latitude above the level
    lo = np.maximum(first - 1, 0)
    z0, z1 = z_m[rows, lo], z_m[rows, first]
    d0, d1 = diameter_m[rows, lo], diameter_m[rows, first]
    u = np.clip((level_m - z0) / np.where(z1 > z0, z1 - z0, 1.0), 0.0, 1.0)
    inside = above.any(axis=1) & (first > 0)  # the level cuts the balloon
    at_level = np.where(inside, d0 + u * (d1 - d0), 0.0)
    widest = np.max(np.where(above, diameter_m, -np.inf), axis=1)
    return at_level, np.where(above.any(axis=1), widest - at_level, -diameter_m.max(axis=1))


def tetra_volume(vert: np.ndarray, elem: np.ndarray) -> np.ndarray:
    """Volume of each row's mesh (rows x vertices x 3), tetrahedra ``elem``."""
    a, b, c, d = (vert[:, elem[:, i]] for i in range(4))
    return np.abs(np.einsum("nij,nij->ni", np.cross(b - a, c - a), d - a)).sum(axis=1) / 6.0


def level_weights(z_unit: np.ndarray, segments: int) -> np.ndarray:
    """Each vertex's interpolation weight on each level (vertices x levels): the hat
    functions of its height in the grid, z_unit in [-1, 1] from the bottom to the top."""
    x = (z_unit + 1.0) / 2.0 * segments
    levels = np.arange(segments + 1)
    return np.clip(1.0 - np.abs(x[:, None] - levels[None, :]), 0.0, 1.0)


def girth_weights(vert_unit: np.ndarray, elem: np.ndarray, segments: int) -> np.ndarray:
    """g: the relative volume's gradient in the level scales at rest (sums to 2)."""
    w = level_weights(vert_unit[:, 2] / np.abs(vert_unit[:, 2]).max(), segments)
    v0 = tetra_volume(vert_unit[None], elem)[0]
    g = np.zeros(segments + 1)
    h = 1e-6
    for k in range(segments + 1):
        rows = []
        for sign in (1.0, -1.0):
            scale = 1.0 + sign * h * w[:, k]
            rows.append(vert_unit * np.stack([scale, scale, np.ones_like(scale)], axis=1))
        up, down = tetra_volume(np.array(rows), elem)
        g[k] = (up - down) / (2.0 * h * v0)
    return g


def stretch_polycoef() -> list[float]:
    """polycoef of s_c - 1 = P(T) for s_c = (1 + T / 2)^-2, least squares on GIRTH_RANGE
    weighted like the spheroid's fit (deformable_balloon.volume_polycoef)."""
    t = np.linspace(*GIRTH_RANGE, 2001)
    s = 1.0 + t / 2.0
    basis = np.stack([t**k for k in range(1, 5)], axis=1)
    coef = np.linalg.lstsq(basis * (s**2)[:, None], (s**-2 - 1.0) * s**2, rcond=None)[0]
    return [0.0, *(float(c) for c in coef)]


def node_names(segments: int) -> list[str]:
    """The grid's nodes in MuJoCo's order (x slowest, z fastest): node_{i}{j}_{k}."""
    return [f"node_{i}{j}_{k}" for i in (0, 1) for j in (0, 1) for k in range(segments + 1)]


def fragment_xml(segments: int, a0: float, c0: float, skin: float, mass_kg: float, node_share: float,
                 stiffness: float, damping: float, z0: float) -> str:
    """The ringed balloon of half-width a0 and half-length c0 (the vertices', the skin outside
    them) as an MJCF fragment for cervix_full.xml, like models/deformable_balloon.xml.

    The nodes lie on the vertices' bounding box, which the mesh holding the sphere's volume
    makes 0.8 % larger than a0 and c0: MuJoCo clamps a vertex outside the nodes' box onto
    it (the poles and the equator's 4 outermost vertices sat 0.44 mm inside the mesh)."""
    vert_unit, elem = unit_sphere_mesh()
    g = girth_weights(vert_unit, elem, segments)
    box = np.abs(vert_unit).max(axis=0)
    half_width, half_length = a0 * box[0], c0 * box[2]  # the nodes'
    n_nodes = 4 * (segments + 1)
    node_mass = mass_kg * node_share / n_nodes
    sq2 = math.sqrt(2.0)
    bodies, width_eq, length_eq = [], [], []
    for name in node_names(segments):
        i, j, k = int(name[5]), int(name[6]), int(name[8:])
        sx, sy = (1.0 if i else -1.0), (1.0 if j else -1.0)
        z = half_length * (2.0 * k / segments - 1.0)
        k_node = 2.0 * stiffness * (g[k] / 2.0) / 4.0  # the membrane, shared by the level's girth
        x, y = sx * half_width, sy * half_width
        bodies.append(
            f'      <body name="corner_{name[5:]}" pos="{x:.7g} {y:.7g} {z:.7g}">\n'
            f'        <inertial pos="0 0 0" mass="{node_mass:.7g}" diaginertia="1e-9 1e-9 1e-9"/>\n'
            f'        <joint name="{name}_r" type="slide" axis="{sx:g} {sy:g} 0" damping="{damping:g}" '
            f'armature="0" stiffness="{k_node:.7g}" springref="0"/>\n'
            f'        <joint name="{name}_z" type="slide" axis="0 0 1" damping="{damping:g}" armature="0"/>\n'
            f'        <body name="{name}"/>\n'
            f'      </body>')
        lead = f"node_00_{k}"
        if name != lead:
            width_eq.append(f'    <joint class="shape" joint1="{name}_r" joint2="{lead}_r"/>')
            length_eq.append(f'    <joint class="shape" joint1="{name}_z" joint2="{lead}_z"/>')
        elif k != segments:  # each level's axial slide follows the top's, in proportion to its height
            length_eq.append(f'    <joint class="shape" joint1="{name}_z" joint2="node_00_{segments}_z" '
                             f'polycoef="0 {2.0 * k / segments - 1.0:.9g} 0 0 0"/>')
    girth = "\n".join(f'      <joint joint="node_00_{k}_r" coef="{g[k] / (sq2 * half_width):.9g}"/>'
                      for k in range(segments + 1))
    vert = vert_unit * np.array([a0, a0, c0])
    vtext = "\n".join("        " + " ".join(f"{x:.7g}" for x in v) for v in vert)
    etext = "\n".join("        " + " ".join(" ".join(str(i) for i in e) for e in elem[r:r + 8])
                      for r in range(0, len(elem), 8))
    inertia = 0.4 * mass_kg * (1 - node_share) * a0**2
    return f"""<mujoco model="deformable_balloon_rings">
  <compiler autolimits="true"/>
  <option integrator="discrete" solver="Newton" cone="elliptic"><flag refsafe="disable"/></option>
  <default>
    <default class="shape"><equality solref="0.001 1" solimp="0.9999 0.9999 0.001"/></default>
  </default>
  <asset><material name="balloon" rgba="0.95 0.85 0.3 0.8"/></asset>
  <worldbody>
    <body name="balloon" pos="0 0 {z0:.7g}">
      <joint name="balloon" type="free" armature="0" damping="100"/>
      <inertial pos="0 0 0" mass="{mass_kg * (1 - node_share):.7g}"
                diaginertia="{inertia:.4g} {inertia:.4g} {inertia:.4g}"/>
      <site name="balloon_center" pos="0 0 0" size="0.001"/>
{chr(10).join(bodies)}
    </body>
  </worldbody>
  <deformable>
    <flex name="balloon" dim="3" dof="trilinear" cellcount="1 1 {segments}" radius="{skin:g}"
          material="balloon"
          node="{' '.join(node_names(segments))}"
          body="{' '.join(['balloon'] * len(vert))}"
          vertex="
{vtext}"
          element="
{etext}">
      <contact contype="0" conaffinity="2" condim="1" solref="0.001 1" solimp="0.9999 0.9999 0.001"
               selfcollide="none"/>
    </flex>
  </deformable>
  <tendon>
    <fixed name="balloon_stretch"><joint joint="node_00_{segments}_z" coef="{1.0 / half_length:.9g}"/></fixed>
    <fixed name="balloon_girth">
{girth}
    </fixed>
  </tendon>
  <equality>
{chr(10).join(width_eq)}
{chr(10).join(length_eq)}
    <tendon name="volume" class="shape" tendon1="balloon_stretch" tendon2="balloon_girth"
            polycoef="{' '.join(f'{c:.9g}' for c in stretch_polycoef())}"/>
  </equality>
  <sensor>
    <contact name="balloon_contacts" num="48" data="found force dist" reduce="mindist"/>
  </sensor>
</mujoco>
"""
