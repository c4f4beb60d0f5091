"""Testing balloon geometries side by side: each geometry under each traction, one table.

The default set is the issue's: 30, 60 and 80 mL spheres, a prolate (axial/radial 1.5) and
an oblate (0.67) 30 mL ellipsoid, each pulled with 0.25, 0.5 and 1 kg. A config file may
replace it with a ``[balloons]`` table: ``geometries`` (a list of inline tables of balloon_*
parameters) and ``traction_kg`` (a list).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from cervixmj import figures
from cervixmj.devices import rigid_balloon
from cervixmj.outputs import write_run, write_table
from cervixmj.parameter import one_line
from cervixmj.params import ParameterError, Params
from cervixmj.simulation import simulate

G = 9.81
DEFAULT_GEOMETRIES: tuple[dict[str, Any], ...] = (
    {"balloon_shape": "sphere", "balloon_fill_ml": 30.0},
    {"balloon_shape": "sphere", "balloon_fill_ml": 60.0},
    {"balloon_shape": "sphere", "balloon_fill_ml": 80.0},
    {"balloon_shape": "ellipsoid", "balloon_fill_ml": 30.0, "balloon_aspect": 1.5},
    {"balloon_shape": "ellipsoid", "balloon_fill_ml": 30.0, "balloon_aspect": 0.67},
)
DEFAULT_TRACTION_KG = (0.25, 0.5, 1.0)


def label(geometry: Mapping[str, Any]) -> str:
    """A geometry's name: fill and shape, then any other parameter it sets."""
    shape = geometry.get("balloon_shape", "sphere")
    name = f"{geometry.get('balloon_fill_ml', 30.0):g} mL {shape}"
    if shape == "ellipsoid":
        name += f" {geometry.get('balloon_aspect', 1.0):g}:1"
    for key, value in geometry.items():
        if key not in ("balloon_shape", "balloon_fill_ml", "balloon_aspect"):
            name += f" {key.removeprefix('balloon_')} {value:g}" if isinstance(value, float | int) \
                else f" {key.removeprefix('balloon_')} {value}"
    return name


def plan(config: Mapping[str, Any] | None) -> tuple[list[dict[str, Any]], list[float]]:
    """Geometries and tractions (kg) from a ``[balloons]`` table, or the defaults."""
    table = (config or {}).get("balloons", {})
    if not isinstance(table, dict):
        raise ParameterError(f"balloons = {table!r}: must be a table [balloons]")
    unknown = set(table) - {"geometries", "traction_kg"}
    if unknown:
        raise ParameterError(f"[balloons] key {sorted(unknown)[0]!r}: expected geometries, traction_kg")
    geometries = table.get("geometries", list(DEFAULT_GEOMETRIES))
    tractions = table.get("traction_kg", list(DEFAULT_TRACTION_KG))
    if not isinstance(geometries, list) or not geometries or not all(isinstance(g, dict) for g in geometries):
        raise ParameterError("[balloons] geometries: must be a non-empty list of inline tables")
    if not isinstance(tractions, list) or not tractions or not all(
            isinstance(t, int | float) and not isinstance(t, bool) and 0 <= t <= 10 for t in tractions):
        raise ParameterError("[balloons] traction_kg: must be a non-empty list of numbers in [0, 10]")
    owned = {s.name for s in rigid_balloon.DEVICE.parameters}
    for g in geometries:
        for key in g:
            if key not in owned:
                raise ParameterError(f"[balloons] geometries: {key!r} is not a balloon parameter "
                                     f"({', '.join(sorted(owned))}); set others at the top level")
    labels = [label(g) for g in geometries]
    if len(set(labels)) < len(labels):
        raise ParameterError("[balloons] geometries: two of them are the same geometry")
    return geometries, [float(t) for t in tractions]


def run_all(base: Params, geometries: Sequence[Mapping[str, Any]], traction_kg: Sequence[float],
            out_dir: str | Path, scenario: str = "pin",
            progress: Callable[[str], None] | None = None) -> str:
    """Simulate every geometry x traction; write runs, the table and the plot; return Markdown."""
    out = Path(out_dir)
    if base.device != rigid_balloon.DEVICE.name:
        raise ParameterError(f"parameter device = {base.device!r}: balloons compares rigid balloons "
                             f"(device = {rigid_balloon.DEVICE.name!r})")
    # Validate every combination before the first run, so bad input writes nothing.
    cases = [(g, kg, base.replace(**g, traction_total_N=kg * G)) for kg in traction_kg for g in geometries]
    rows, curves = [], []
    for geometry, kg, p in cases:
        name = f"{label(geometry)}, {kg:g} kg"
        if progress is not None:
            progress(name)
        try:
            traj = simulate(p, scenario, "full")
        except RuntimeError as exc:  # a failed run is its own row; the comparison goes on
            rows.append({"balloon": label(geometry), "traction_kg": kg, "traction_N": p.traction_total_N,
                         "radial_diameter_cm": 200 * rigid_balloon.semi_axes_m(p)[0],
                         "end_reason": "failed: " + one_line(exc)})
            continue
        write_run(traj, out / name.replace(" ", "_").replace(",", "").replace(":", "-"))
        s = traj.summary
        rows.append({
            "balloon": label(geometry),
            "traction_kg": kg,
            "traction_N": p.traction_total_N,
            "radial_diameter_cm": 200 * rigid_balloon.semi_axes_m(p)[0],
            "end_reason": s["end_reason"],
            "expulsion_time_h": s["expulsion_time_h"] if s["expulsion_time_h"] is not None else float("nan"),
            "dilation_at_expulsion_cm": (s["dilation_at_expulsion_cm"]
                                         if s["dilation_at_expulsion_cm"] is not None else float("nan")),
            "end_time_h": s["end_time_h"],
            "max_k1_Nm_per_rad": s["max_k1_Nm_per_rad"],
            "max_k2_N_per_m": s["max_k2_N_per_m"],
            "peak_contact_force_N": s["peak_contact_force_N"],
        })
        curves.append((label(geometry), kg, traj.columns, s))
    keys = list(next((r for r in rows if "end_time_h" in r), rows[0]))
    rows = [{k: r.get(k, float("nan")) for k in keys} for r in rows]
    md = write_table(rows, out / "balloons.csv", out / "balloons.md")
    figures.balloon_figure(curves, out / "balloons.png")
    return md
