"""The paper's three scenarios on the quarter model, side by side with what the paper reports.

For each scenario the MuJoCo run and the reference ODE are written to their own folders,
a long-form comparison table (CSV and Markdown) lists paper / MuJoCo / reference values,
and one PNG per scenario redraws the paper's Figs. 4-6, all in one output folder that is
cervixmj's (``outputs.claimed``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

from cervixmj import figures, laws, reference, smith2013, variants
from cervixmj.control import SCENARIOS
from cervixmj.induction import Induction
from cervixmj.outputs import claimed, write_run, write_table
from cervixmj.params import ParameterError
from cervixmj.simulation import simulate

QUANTITIES = ("final_dilation_cm", "final_effacement_cm", "end_time_h", "plateau_rate_cm_per_h",
              "max_k1_Nm_per_rad", "max_k2_N_per_m")


def comparison_rows(runs: dict[str, tuple[Any, Any]]) -> list[dict[str, Any]]:
    rows = []
    for scenario, (engine, ref) in runs.items():
        for q in QUANTITIES:
            e, r = engine.summary[q], ref.summary[q]
            rows.append({
                "scenario": scenario,
                "quantity": q,
                "paper": smith2013.REPORTED[scenario][q],
                "mujoco": e,
                "reference_ode": r,
                "mujoco_minus_reference": e - r,
            })
    return rows


def reproduce(base: Induction, out_dir: str | Path,
              progress: Callable[[str], None] | None = None) -> tuple[str, dict[str, Any]]:
    """Run ``base`` in all three scenarios (its own is replaced by each), on the paper's
    model; returns the Markdown table and the runs by scenario."""
    out = Path(out_dir)
    p = base.params
    if base.model != variants.PAPER_MODEL:
        raise ParameterError(f"the paper's scenarios are of the {variants.PAPER_MODEL} model, not "
                             f"the {base.model} model")
    if p.tissue_law != laws.PAPER_LAW:
        raise ParameterError(f"parameter tissue_law = {p.tissue_law!r}: the paper's scenarios and "
                             "their reference are the rate-feedback law")
    runs = {}
    with claimed(out):
        for scenario in SCENARIOS:
            if progress is not None:
                progress(scenario)
            induction = dataclasses.replace(base, scenario=scenario)
            engine = simulate(induction)
            ref = reference.solve(induction)
            write_run(engine, out / scenario)
            write_run(ref, out / f"{scenario}_reference")
            figures.scenario_figure(scenario, engine.columns, ref.columns,
                                    out / f"figure{figures.PAPER_FIGURE[scenario]}_{scenario}.png")
            runs[scenario] = (engine, ref)
        md = write_table(comparison_rows(runs), out / "comparison.csv", out / "comparison.md")
    return md, runs
