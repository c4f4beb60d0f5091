"""Global sensitivity analysis: Sobol' indices (SALib) of what an induction produces.

The file names the model, base parameters, ``[ranges]`` (parameter = [low, high]), the
base sample size ``n`` (a power of two), a ``seed``, and the ``outputs`` to analyse (summary
scalars; default: expulsion time, dilation at expulsion, peak K1). Saltelli's scheme
(``SALib.sample.sobol``) needs n (D + 2) inductions for D parameters (n (2D + 2) with
``second_order = true``); they run as a sweep in ``DIR/sweep/`` (batched, resumable, on Dask
if asked). First-order (S1) and total (ST) indices with 95 % confidence intervals go to
``DIR/indices.csv`` and ``.md`` and a bar chart ``DIR/indices.png``. An output with missing
values (e.g. no expulsion in part of the space) is reported with how many, and no indices.
"""

from __future__ import annotations

import difflib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from SALib.analyze import sobol as sobol_analyze
from SALib.sample import sobol as sobol_sample

from cervixmj import figures, variants
from cervixmj import params as params_mod
from cervixmj.control import SCENARIOS
from cervixmj.induction import Induction
from cervixmj.outputs import write_table
from cervixmj.params import ParameterError
from cervixmj.sweep import CHUNK_SIZE, Sweep, parse_ranges, run_sweep, table

DEFAULT_OUTPUTS = ("expulsion_time_h", "dilation_at_expulsion_cm", "max_k1_Nm_per_rad")


def problem_from_config(cfg: Mapping[str, Any]) -> tuple[str, str, dict, dict, dict]:
    """(model, scenario, base, SALib problem, options) from a sensitivity file."""
    unknown = set(cfg) - {"model", "scenario", "base", "ranges", "n", "seed", "outputs",
                          "second_order"}
    if unknown:
        raise ParameterError(f"sensitivity file key {sorted(unknown)[0]!r} is not known")
    model, scenario = cfg.get("model", variants.WHOLE_MODEL), cfg.get("scenario", "pin")
    if not isinstance(scenario, str):
        raise ParameterError(f"scenario = {scenario!r}: must be one of {', '.join(SCENARIOS)}")
    if not isinstance(model, str) or model not in variants.REGISTRY:
        raise ParameterError(f"model = {model!r}: must be one of "
                             f"{', '.join(repr(m) for m in variants.REGISTRY)}")
    if scenario not in SCENARIOS:
        raise ParameterError(f"scenario = {scenario!r}: must be one of {', '.join(SCENARIOS)}")
    base = dict(table(cfg, "base", "sensitivity file"))
    params_mod.load(base, base=params_mod.defaults(model))
    ranges = parse_ranges(table(cfg, "ranges", "sensitivity file"), "[ranges]", minimum=2)
    n = cfg.get("n", 64)
    if not isinstance(n, int) or isinstance(n, bool) or n < 2 or n & (n - 1) or n > 2**16:
        raise ParameterError(f"n = {n!r}: must be a power of two in [2, 65536] (Sobol' sequence)")
    seed = cfg.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool) or not 0 <= seed < 2**32:
        raise ParameterError(f"seed = {seed!r}: must be an integer in [0, 2^32)")
    outputs = cfg.get("outputs", list(DEFAULT_OUTPUTS))
    if not isinstance(outputs, list) or not outputs or not all(isinstance(o, str) for o in outputs):
        raise ParameterError("outputs: must be a list of summary.json names")
    known = numeric_outputs(model, scenario, base)
    for o in outputs:
        if known is not None and o not in known:
            close = difflib.get_close_matches(o, known, n=3)
            raise ParameterError(f"outputs: {o!r} is not a number in this model's summary.json"
                                 + (f" (did you mean {', '.join(close)}?)" if close else ""))
    second = cfg.get("second_order", False)
    if not isinstance(second, bool):
        raise ParameterError(f"second_order = {second!r}: must be true or false")
    problem = {"num_vars": len(ranges), "names": list(ranges), "bounds": list(ranges.values())}
    return model, scenario, base, problem, {"n": n, "seed": seed, "outputs": outputs,
                                            "second_order": second}


def numeric_outputs(model: str, scenario: str, base: dict) -> list[str] | None:
    """The summary.json names that are numbers for this model and device (from a two-step
    run of the base), or None when the base cannot run at all."""
    from cervixmj.simulation import simulate

    try:
        induction = Induction.of(model, scenario, config=base)
        summary = simulate(induction.with_params(
            max_time_h=2 * induction.params.timestep_s / 3600.0)).summary
    except (ParameterError, RuntimeError):
        return None
    return [k for k, v in summary.items()
            if v is None or (isinstance(v, int | float) and not isinstance(v, bool))]


def run(cfg: Mapping[str, Any], out_dir: str | Path, *, chunk_size: int = CHUNK_SIZE,
        **kwargs: Any) -> str:
    """Sample, run the inductions as a sweep, analyse; returns the Markdown table."""
    model, scenario, base, problem, opt = problem_from_config(cfg)
    x = sobol_sample.sample(problem, opt["n"], calc_second_order=opt["second_order"],
                            seed=opt["seed"])
    points = [{name: float(v) for name, v in zip(problem["names"], row)} for row in x]
    out = Path(out_dir)
    table = run_sweep(Sweep(model, scenario, base, points, out / "sweep", chunk_size), **kwargs)
    by_index = {r["induction"]: r for r in table.to_pylist()}
    rows, bars = [], {}
    for output in opt["outputs"]:
        values = np.array([np.nan if by_index[i].get(output) is None else by_index[i][output]
                           for i in range(len(points))], dtype=float)
        missing = int(np.isnan(values).sum())
        if missing:
            for name in problem["names"]:
                rows.append({"output": output, "parameter": name, "S1": float("nan"),
                             "S1_conf": float("nan"), "ST": float("nan"), "ST_conf": float("nan"),
                             "note": f"{missing} of {len(values)} inductions have no value"})
            continue
        si = sobol_analyze.analyze(problem, values, calc_second_order=opt["second_order"],
                                   seed=opt["seed"])
        for k, name in enumerate(problem["names"]):
            rows.append({"output": output, "parameter": name, "S1": float(si["S1"][k]),
                         "S1_conf": float(si["S1_conf"][k]), "ST": float(si["ST"][k]),
                         "ST_conf": float(si["ST_conf"][k]), "note": ""})
        bars[output] = (problem["names"], si)
    if not bars:
        raise RuntimeError(f"no output had a value in every induction, so no index could be computed "
                           f"(statuses in {out / 'sweep' / 'results.csv'})")
    md = write_table(rows, out / "indices.csv", out / "indices.md")
    figures.sensitivity_figure(bars, out / "indices.png")
    return md
