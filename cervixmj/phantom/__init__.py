"""The electro-mechanical phantom of Smith 2013's "Future work": time-compressed twins of
clinical inductions with the true inertia, the motor commands that play them, the live
controller and the motors they need (docs/phantom.md).

    induction = Induction(p, "pin")             # a clinical induction (cervixmj.induction)
    fast = accelerate(p, 45.0)                  # the clinical set played in 45 s
    run = run_accelerated(induction, 45.0)      # simulated, judged against the clinical run
    write(run, "results/phantom")               # the run folder, motor files included
    search = find_fastest(induction)            # the shortest D within 2 %
"""

from cervixmj.phantom.controller import Motor, PhantomController, motors
from cervixmj.phantom.departure import departure_pct
from cervixmj.phantom.runs import PhantomRun, run_accelerated, write
from cervixmj.phantom.scaling import accelerate, clinical_twin, time_scale
from cervixmj.phantom.search import Search, find_fastest

__all__ = ["Motor", "PhantomController", "PhantomRun", "Search", "accelerate", "clinical_twin",
           "departure_pct", "find_fastest", "motors", "run_accelerated", "time_scale", "write"]
