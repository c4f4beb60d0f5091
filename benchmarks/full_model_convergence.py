"""Timestep convergence of the full model (30 mL balloon, defaults).

    .venv/bin/python benchmarks/full_model_convergence.py

Prints, per timestep: expulsion time and its change from the previous (twice as long)
step, dilation at expulsion, deepest penetration, the held-phase peak contact force and
max K1, and the loop's wall time. docs/full-model.md quotes this output.
"""

from __future__ import annotations

from cervixmj import simulate
from cervixmj.induction import Induction
from cervixmj.params import defaults


def main() -> None:
    print("| timestep [s] | expulsion [h] | change [%] | dilation at expulsion [cm] "
          "| max penetration [cm] | peak contact force [N] | max K1 [N m/rad] | wall [s] |")
    print("|---|---|---|---|---|---|---|---|")
    previous = None
    for dt in (20.0, 10.0, 5.0, 2.5):
        s = simulate(Induction(defaults("full").replace(timestep_s=dt), "pin", "full")).summary
        t = s["expulsion_time_h"]
        change = "" if previous is None else f"{100 * (t / previous - 1):+.2f}"
        print(f"| {dt:g} | {t:.3f} | {change} | {s['dilation_at_expulsion_cm']:.3f} | "
              f"{s['max_penetration_cm']:.4f} | {s['peak_contact_force_N']:.1f} | "
              f"{s['max_k1_Nm_per_rad']:.3f} | {s['wall_time_s']:.2f} |")
        previous = t


if __name__ == "__main__":
    main()
