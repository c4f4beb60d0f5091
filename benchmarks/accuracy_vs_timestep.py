"""Accuracy of the MuJoCo quarter model against the reference ODE, per timestep.

    .venv/bin/python benchmarks/accuracy_vs_timestep.py

Prints, for each timestep and scenario, the largest dilation difference over the run, the
end-time and peak-spring differences, the Eq. 4 closure error and the loop's wall time.
The table in docs/numerics.md is this script's output.
"""

from __future__ import annotations

import numpy as np

from cervixmj import reference, simulate
from cervixmj.control import SCENARIOS
from cervixmj.induction import Induction
from cervixmj.params import defaults

TIMESTEPS_S = (2.0, 5.0, 10.0, 20.0, 30.0)


def main() -> None:
    refs = {s: reference.solve(Induction(defaults("quarter"), s)) for s in SCENARIOS}
    print("| timestep [s] | scenario | max abs dilation diff [cm] | end time diff [%] "
          "| max K diff [%] | closure error [cm] | loop wall time [s] |")
    print("|---|---|---|---|---|---|---|")
    for dt in TIMESTEPS_S:
        for s in SCENARIOS:
            e, r = simulate(Induction(defaults("quarter").replace(timestep_s=dt), s)), refs[s]
            dil = np.abs(e["dilation_cm"] - np.interp(e["time_s"], r["time_s"], r["dilation_cm"]))
            end = 100 * (e.summary["end_time_h"] / r.summary["end_time_h"] - 1)
            key = "max_k2_N_per_m" if s == "slide" else "max_k1_Nm_per_rad"
            k = 100 * (e.summary[key] / r.summary[key] - 1)
            print(f"| {dt:g} | {s} | {dil.max():.4f} | {end:+.3f} | {k:+.2f} | "
                  f"{e.summary['max_closure_error_cm']:.1e} | {e.summary['wall_time_s']:.3f} |")


if __name__ == "__main__":
    main()
