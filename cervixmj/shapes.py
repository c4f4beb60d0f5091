"""A rigid balloon's own shape: an axisymmetric profile (CSV) or a closed triangle mesh (STL,
OBJ), read and checked once, as the vertices and faces MuJoCo is given.

Both are in centimetres with the z axis along the canal (up, into the uterus). The fill
volume follows from the shape (water, 1 g/mL). MuJoCo collides a mesh as its convex hull
(docs/full-model.md), so a waist in a profile does not touch the os.
"""

from __future__ import annotations

import csv
import functools
import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from cervixmj.parameter import ParameterError

#: azimuthal segments of a revolved profile: a sphere's inscribed radius is cos(pi/128) of
#: its own (0.03 % short)
SEGMENTS = 128
PROFILE_COLUMNS = ("z_cm", "r_cm")


@dataclass(frozen=True)
class Shape:
    """Vertices (m, about the centroid) and faces of a closed surface, and its measures."""

    vertices_m: np.ndarray
    faces: np.ndarray
    volume_m3: float
    radial_m: float  # the widest radius from the axis through the centroid
    bottom_m: float  # how far its lowest point lies below the centroid
    top_m: float

    @property
    def fill_ml(self) -> float:
        return self.volume_m3 * 1e6


def _error(name: str, path: str, why: str) -> ParameterError:
    return ParameterError(f"parameter {name} = {path!r}: {why}")


def _cell_index(key: np.ndarray) -> np.ndarray:
    """One integer per grid cell, in the cells' lexicographic order (|key| < 500 001)."""
    return (key[:, 0] * 1_000_003 + key[:, 1]) * 1_000_003 + key[:, 2]


def _candidate_pairs(tri: np.ndarray) -> np.ndarray:
    """Pairs (i < j) of triangles whose bounding boxes overlap, found through a grid of
    cells as large as the largest triangle."""
    lo, hi = tri.min(axis=1), tri.max(axis=1)
    cell = float((hi - lo).max()) or 1.0
    key = np.floor(lo / cell).astype(np.int64)  # every box spans at most two cells per axis
    order = np.lexsort(key.T[::-1])
    sorted_keys = key[order]
    fk = _cell_index(sorted_keys)
    pairs = []
    for offset in np.array(np.meshgrid(*[(-1, 0, 1)] * 3, indexing="ij")).reshape(3, -1).T:
        # the triangles in the neighbouring cell, by binary search on the sorted cells
        ft = _cell_index(sorted_keys + offset)
        start, stop = np.searchsorted(fk, ft, "left"), np.searchsorted(fk, ft, "right")
        counts = stop - start
        if not counts.any():
            continue
        i = np.repeat(np.arange(len(order)), counts)
        first = np.cumsum(counts) - counts  # where each triangle's run of neighbours begins
        j = np.repeat(start - first, counts) + np.arange(counts.sum())
        pairs.append(np.stack([order[i], order[j]], axis=1))
    both = np.concatenate(pairs)
    both = np.unique(np.sort(both, axis=1), axis=0)
    both = both[both[:, 0] < both[:, 1]]
    overlap = ((lo[both[:, 0]] <= hi[both[:, 1]]) & (lo[both[:, 1]] <= hi[both[:, 0]])).all(axis=1)
    return both[overlap]


def _intersecting(tri: np.ndarray, faces: np.ndarray) -> int:
    """How many pairs of triangles that share no vertex cross each other: the separating-axis
    test on the two normals and the nine edge-edge directions, with a tolerance of 1e-9 of
    the surface's size (touching is not crossing)."""
    pairs = _candidate_pairs(tri)
    shared = (faces[pairs[:, 0]][:, :, None] == faces[pairs[:, 1]][:, None, :]).any(axis=(1, 2))
    pairs = pairs[~shared]
    if not len(pairs):
        return 0
    a, b = tri[pairs[:, 0]], tri[pairs[:, 1]]
    ea = np.roll(a, -1, axis=1) - a
    eb = np.roll(b, -1, axis=1) - b
    axes = [np.cross(ea[:, 0], ea[:, 1]), np.cross(eb[:, 0], eb[:, 1])]
    axes += [np.cross(ea[:, m], eb[:, n]) for m in range(3) for n in range(3)]
    tol = 1e-9 * float(np.ptp(tri.reshape(-1, 3), axis=0).max())
    separated = np.zeros(len(pairs), dtype=bool)
    for axis in axes:
        size = np.linalg.norm(axis, axis=1)
        ok = size > 1e-30
        unit = axis / np.where(ok, size, 1.0)[:, None]
        pa, pb = np.einsum("nkj,nj->nk", a, unit), np.einsum("nkj,nj->nk", b, unit)
        apart = (pa.max(axis=1) <= pb.min(axis=1) + tol) | (pb.max(axis=1) <= pa.min(axis=1) + tol)
        separated |= ok & apart
    return int((~separated).sum())


def _closed(name: str, path: str, vertices: np.ndarray, faces: np.ndarray, crossings: bool = True
            ) -> Shape:
    """Measure a triangle surface, refusing one that is open (an edge not shared by exactly
    two faces), crosses itself (checked where ``crossings``), or encloses no volume."""
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    if (counts != 2).any():
        raise _error(name, path, f"the surface is open ({int((counts != 2).sum())} edges not shared "
                     "by exactly two faces); a balloon must be closed and watertight")
    crossing = _intersecting(vertices[faces], faces) if crossings else 0
    if crossing:
        raise _error(name, path, f"the surface crosses itself ({crossing} pairs of faces "
                     "intersect); a balloon must be one closed surface")
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    cross = np.cross(a, b)
    signed = np.einsum("ij,ij->i", cross, c) / 6.0  # tetrahedra to the origin
    volume = float(signed.sum())
    if abs(volume) < 1e-12:
        raise _error(name, path, "the surface encloses no volume")
    centroid = ((a + b + c) * signed[:, None]).sum(axis=0) / (4.0 * volume)
    v = vertices - centroid
    return Shape(v, faces if volume > 0 else faces[:, ::-1], abs(volume),
                 float(np.hypot(v[:, 0], v[:, 1]).max()), float(-v[:, 2].min()), float(v[:, 2].max()))


#: no shape file's point lies further than this from its origin (cm): a balloon's fits in the
#: lower uterine segment (3 cm or so); 1e308 reached MuJoCo as non-finite vertices
MAX_EXTENT_CM = 100.0


def _stamp(path: str) -> tuple[str, float]:
    """(path, mtime), the mtime -1 for a missing file and -2 for one that is not a regular
    file (a folder, a FIFO, /dev/zero: "no such file" said the wrong thing)."""
    p = Path(path)
    if not p.exists():
        return path, -1.0
    if not p.is_file():
        return path, -2.0
    return str(p.resolve()), p.stat().st_mtime


def _missing(name: str, path: str, mtime: float) -> ParameterError | None:
    if mtime == -1.0:
        return _error(name, path, "no such file")
    if mtime == -2.0:
        return _error(name, path, "is not a regular file (a folder, pipe or device)")
    return None


def profile(path: str, name: str = "balloon_profile_file") -> Shape:
    return _profile(*_stamp(path), name)


@functools.lru_cache(maxsize=16)
def _profile(path: str, mtime: float, name: str) -> Shape:
    """A profile's surface of revolution: rows of (z_cm, r_cm), z increasing, r >= 0; ends
    with r > 0 are closed by flat caps."""
    if (missing := _missing(name, path, mtime)) is not None:
        raise missing
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(line for line in fh if not line.startswith("#")))
    except (OSError, UnicodeDecodeError) as exc:
        raise _error(name, path, f"cannot be read ({exc})") from None
    if not rows or tuple(c.strip() for c in rows[0]) != PROFILE_COLUMNS:
        raise _error(name, path, f"needs the header {','.join(PROFILE_COLUMNS)} (cm)")
    try:
        zr = np.array([[float(c) for c in row] for row in rows[1:] if row], dtype=float)
    except ValueError:
        raise _error(name, path, "has a non-numeric value") from None
    if zr.ndim != 2 or zr.shape[1] != 2 or len(zr) < 3 or not np.isfinite(zr).all():
        raise _error(name, path, "needs at least 3 rows of two finite numbers")
    if np.abs(zr).max() > MAX_EXTENT_CM:
        raise _error(name, path, f"a point {np.abs(zr).max():g} cm from the origin; a balloon's "
                     f"lie within {MAX_EXTENT_CM:g} cm (the file is in cm)")
    z, r = zr[:, 0] / 100.0, zr[:, 1] / 100.0
    if not (np.diff(z) > 0).all():
        raise _error(name, path, "z_cm must increase from row to row (a single-valued profile)")
    if (r < 0).any():
        raise _error(name, path, f"a negative radius, r_cm = {100 * r.min():g}")
    if (r[1:-1] <= 0).any():
        raise _error(name, path, "the radius is 0 inside the profile (two balloons, not one)")
    ring = np.linspace(0.0, 2.0 * math.pi, SEGMENTS, endpoint=False)
    vertices, index = [], []
    for zi, ri in zip(z, r):  # a point where the radius is 0, else a ring
        index.append(len(vertices))
        if ri == 0.0:
            vertices.append([0.0, 0.0, zi])
        else:
            vertices += [[ri * math.cos(a), ri * math.sin(a), zi] for a in ring]
    faces: list[list[int]] = []
    for k in range(len(z) - 1):
        i, j, n = index[k], index[k + 1], SEGMENTS
        for s in range(n):
            t = (s + 1) % n
            if r[k] == 0.0:
                faces.append([i, j + s, j + t])
            elif r[k + 1] == 0.0:
                faces.append([i + s, j, i + t])
            else:
                faces += [[i + s, j + s, j + t], [i + s, j + t, i + t]]
    for k, outward in ((0, False), (len(z) - 1, True)):  # flat caps on open ends
        if r[k] > 0.0:
            vertices.append([0.0, 0.0, z[k]])
            c, i = len(vertices) - 1, index[k]
            for s in range(SEGMENTS):
                t = (s + 1) % SEGMENTS
                faces.append([c, i + s, i + t] if outward else [c, i + t, i + s])
    # a single-valued profile's surface of revolution cannot cross itself
    return _closed(name, path, np.array(vertices), np.array(faces, dtype=int), crossings=False)


def mesh(path: str, name: str = "balloon_mesh_file") -> Shape:
    return _mesh(*_stamp(path), name)


@functools.lru_cache(maxsize=16)
def _mesh(path: str, mtime: float, name: str) -> Shape:
    """An STL or OBJ file, as MuJoCo reads it (repeated vertices welded), in cm."""
    if (missing := _missing(name, path, mtime)) is not None:
        raise missing
    if Path(path).suffix.lower() not in (".stl", ".obj"):
        raise _error(name, path, "must be an .stl or .obj file")
    spec = mujoco.MjSpec()
    spec.add_mesh(name="shape", file=path)
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname="shape")
    try:
        model = spec.compile()
    except ValueError as exc:
        raise _error(name, path, f"MuJoCo cannot read it: {' '.join(str(exc).split())}") from None
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, model.mesh_quat[0])
    vertices = model.mesh_vert @ rot.reshape(3, 3).T + model.mesh_pos[0]  # as in the file
    return _closed(name, path, vertices / 100.0, model.mesh_face.astype(int))
