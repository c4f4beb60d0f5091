"""Where a deformable-balloon induction's wall time goes, step by step: for each step that
took over a second (or from ``--from-h`` on), its MuJoCo steps and their mean cost, every
law solve in it (coupled per-arm Newton-Broyden, n = 4, or the shared fallback, n = 1:
probes, converged or not, seconds), and at the finest substeps tried the constraint
solver's iterations, contacts and constraint rows.

    .venv/bin/python benchmarks/deformable_step_cost.py --incline 75 --fill 80 --from-h 5.835

Run it under ``timeout``: a held 80 mL balloon crawls. ``--incline`` sets the uterine
plates' angle before the model is built (variants.UTERUS_INCLINE_DEG; default 60, the
model's). It replaces ``Single.step`` by one that steps substep by substep to read
``solver_niter`` and ``ncon``: the per-step wall times include that Python loop.
docs/full-model.md, "Deformable balloon (experimental)", has what it measured.
"""

from __future__ import annotations

import argparse
import json
import time

import mujoco
import numpy as np

from cervixmj import engine, simulation, variants
from cervixmj.laws import rate_feedback
from cervixmj.params import defaults


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--incline", type=float, default=variants.UTERUS_INCLINE_DEG)
    ap.add_argument("--fill", type=float, default=80.0)
    ap.add_argument("--step", type=float, default=10.0)
    ap.add_argument("--max-time-h", type=float, default=10.0)
    ap.add_argument("--from-h", type=float, default=99.0, help="log every step from this time on")
    a = ap.parse_args()
    variants.UTERUS_INCLINE_DEG = a.incline

    solves: list[tuple[int, int, bool, float]] = []
    solve = rate_feedback.ImplicitLaw.solve

    def counted(self, probe, desired, ids=None):
        p0, t0 = self.probes, time.perf_counter()
        e, failed = solve(self, probe, desired, ids)
        solves.append((self.n, self.probes - p0, bool(np.any(failed)), time.perf_counter() - t0))
        return e, failed

    stats: list[tuple[int, int, int, int]] = []

    def step(self, ids):
        m = int(self.substeps[0])
        mujoco.mj_setState(self.model, self.data, self._saved, engine._STATE)
        self.model.opt.timestep = self.timestep / m
        for _ in range(m):
            mujoco.mj_step(self.model, self.data)
            stats.append((m, int(self.data.solver_niter[0]), self.data.ncon, self.data.nefc))
        self.model.opt.timestep = self.timestep
        self.steps[0] += m

    rate_feedback.ImplicitLaw.solve = counted
    engine.Single.step = step
    p = defaults("full").replace(device="deformable_balloon", balloon_fill_ml=a.fill,
                                 timestep_s=a.step, max_time_h=a.max_time_h)
    steps = simulation.stepwise([p], "pin", "full", engine.Single)
    tic = time.perf_counter()
    try:
        while True:
            solves.clear()
            stats.clear()
            t0 = time.perf_counter()
            row = next(steps)
            dt = time.perf_counter() - t0
            t_h = row[0, 0] / 3600.0
            if t_h >= a.from_h or dt > 1.0:
                st = np.array(stats)
                fine = st[st[:, 0] == st[:, 0].max()]
                law = " ".join(f"(n={n} probes={k} {'failed' if f else 'ok'} {w:.1f}s)"
                               for n, k, f, w in solves)
                print(f"t={t_h:.4f} h wall={dt:.2f} s mj_step={len(st)} at "
                      f"{1e6 * dt / len(st):.0f} us; law: {law}; at {int(fine[0, 0])} substeps: "
                      f"solver iterations {fine[:, 1].mean():.2f} (max {int(fine[:, 1].max())}), "
                      f"contacts {fine[:, 2].mean():.0f} (max {int(fine[:, 2].max())}), "
                      f"rows max {int(fine[:, 3].max())}", flush=True)
    except StopIteration as end:
        (result,) = end.value
        if isinstance(result, Exception):
            print("failed:", result)
        else:
            s = result.summary
            print(json.dumps({k: s.get(k) for k in (
                "end_reason", "expulsion_time_h", "dilation_at_expulsion_cm", "max_volume_error_pct",
                "min_balloon_width_cm", "split_steps", "controller_discontinuities")}))
    print(f"wall {time.perf_counter() - tic:.1f} s")


if __name__ == "__main__":
    main()
