"""Real time: an induction stepped at the pace of the wall clock, as the phantom's controller
would run it, with what it takes per step (the latency percentiles) and how much faster than
real time it could go (the sustained real-time factor); optionally streamed live to a rerun
viewer. The loop is the simulator's own (``simulation.stepwise``), tissue law in it.
"""

from __future__ import annotations

import dataclasses
import socket
import time
from collections.abc import Callable, Iterator
from urllib.parse import urlparse

import numpy as np

from cervixmj import simulation
from cervixmj.engine import Single
from cervixmj.induction import Induction
from cervixmj.parameter import ParameterError
from cervixmj.params import Params
from cervixmj.trajectory import Trajectory

DEFAULT_VIEWER = "rerun+http://127.0.0.1:9876/proxy"  # what `rerun` listens on by default
LIVE_HZ = 30.0  # live samples per wall second: a viewer needs no more, and 1 kHz would flood it
SLEEP_AHEAD_S = 2e-4  # sleep only when this far ahead of the wall clock (sleep is coarse)


@dataclasses.dataclass
class Pacing:
    """What pacing a run measured. ``step_s``: wall time of each step's computation (the
    law's probes included, the sleeps not); ``late``: steps that finished after their
    wall-clock deadline."""

    sim_s: float
    wall_s: float
    setup_s: float
    step_s: np.ndarray
    late: int
    paced: bool
    speed: float

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per second of computation: what the loop could sustain unpaced."""
        return self.sim_s / max(float(self.step_s.sum()), 1e-12)

    def report(self) -> dict[str, float | int | bool]:
        ms = 1e3 * self.step_s if self.step_s.size else np.zeros(1)
        return {
            "realtime_paced": self.paced, "realtime_speed": self.speed,
            "real_time_factor_sustained": self.real_time_factor,
            "real_time_factor_achieved": self.sim_s / max(self.wall_s, 1e-12),
            "steps": int(self.step_s.size), "late_steps": self.late,
            "step_latency_ms_p50": float(np.percentile(ms, 50)),
            "step_latency_ms_p99": float(np.percentile(ms, 99)),
            "step_latency_ms_max": float(ms.max()),
            "setup_s": self.setup_s, "simulated_s": self.sim_s, "wall_s": self.wall_s,
        }

    def line(self) -> str:
        r = self.report()
        paced = (f"paced at {self.speed:g}x real time, {r['late_steps']} of {r['steps']} steps late; "
                 if self.paced else "unpaced; ")
        return (f"real time: {paced}sustained real-time factor {r['real_time_factor_sustained']:.3g}; "
                f"step latency p50 {r['step_latency_ms_p50']:.3f} ms, p99 {r['step_latency_ms_p99']:.3f} ms, "
                f"max {r['step_latency_ms_max']:.3f} ms")


def pace(steps: Iterator[float], *, speed: float = 1.0, paced: bool = True,
         on_step: Callable[[float], None] | None = None) -> tuple[Pacing, object]:
    """Drive ``steps`` (a generator yielding the simulated time after each step, returning a
    result) so that simulated time runs ``speed`` times the wall clock, or as fast as it can
    (``paced=False``). Returns the measurements and the generator's result."""
    step_s: list[float] = []
    late, t_sim = 0, 0.0
    tic = time.perf_counter()
    try:
        t_sim = next(steps)  # the first step, with the model's build: setup
    except StopIteration as end:
        return Pacing(0.0, 0.0, time.perf_counter() - tic, np.zeros(0), 0, paced, speed), end.value
    start = time.perf_counter()
    setup = start - tic
    origin = start - t_sim / speed  # wall time at which simulated time 0 would have been
    result = None
    while True:
        before = time.perf_counter()
        try:
            t_sim = next(steps)
        except StopIteration as end:
            result = end.value
            break
        after = time.perf_counter()
        step_s.append(after - before)
        if on_step is not None:
            on_step(t_sim)
        if paced:
            ahead = origin + t_sim / speed - time.perf_counter()
            if ahead > SLEEP_AHEAD_S:
                time.sleep(ahead)
            elif ahead < 0.0:
                late += 1
    wall = time.perf_counter() - start
    return Pacing(t_sim, wall, setup, np.array(step_s), late, paced, speed), result


class LiveViewer:
    """Streams a run's dilation, rates and springs to a running rerun viewer (gRPC), at most
    :data:`LIVE_HZ` samples per wall second. Refuses, with one line, a viewer it cannot reach."""

    def __init__(self, url: str, layout: simulation.Layout, p: Params):
        import rerun as rr

        check_viewer(url)
        self.rr, self.layout, self.p = rr, layout, p
        self.rec = rr.RecordingStream("cervixmj-realtime", send_properties=False)
        self.rec.set_log_time_enabled(False)
        self.rec.set_log_tick_enabled(False)
        self.rec.connect_grpc(url)
        # rerun imports its Arrow conversions on first use: do it now, not inside the paced loop
        rr.Scalars(0.0)
        params = "\n".join(f"{k} = {v!r}" for k, v in p.as_dict().items())
        self.rec.log("info/params", rr.TextDocument(params), static=True)
        self.last = -np.inf
        self.samples = 0

    def log(self, row: np.ndarray) -> None:
        now = time.perf_counter()
        if now - self.last < 1.0 / LIVE_HZ:
            return
        self.last = now
        rr, b, rec = self.rr, self.layout.blocks, self.rec
        q = row[b["qpos"]]
        dilation = 200.0 * (self.p.initial_opening_m + q[self.layout.dof_p1])
        rec.set_time("induction_time", duration=float(row[b["t"]][0]))
        rec.log("plots/dilation_cm", rr.Scalars(float(dilation.mean())))
        rec.log("plots/dilation_rate_cm_per_h/measured", rr.Scalars(2.0 * float(row[b["rate"]].mean())))
        rec.log("plots/dilation_rate_cm_per_h/desired", rr.Scalars(2.0 * float(row[b["desired"]][0])))
        # one entity per quantity, one series per arm
        rec.log("plots/dilation_cm_per_arm", rr.Scalars(dilation))
        rec.log("plots/k1_Nm_per_rad", rr.Scalars(row[b["k1"]]))
        rec.log("plots/k2_N_per_m", rr.Scalars(row[b["k2"]]))
        self.samples += 1

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()


def check_viewer(url: str, timeout_s: float = 1.0) -> None:
    """ParameterError unless something listens at the viewer's address (rerun's SDK would
    buffer silently, and the run would look live while nobody watches)."""
    where = urlparse(url)
    if where.scheme not in ("rerun", "rerun+http", "rerun+https") or not where.hostname:
        raise ParameterError(f"--rerun-live {url!r}: expected a rerun gRPC URL such as {DEFAULT_VIEWER}")
    port = where.port or 9876
    try:
        socket.create_connection((where.hostname, port), timeout=timeout_s).close()
    except OSError as exc:
        raise ParameterError(
            f"--rerun-live {url!r}: no rerun viewer listening at {where.hostname}:{port} "
            f"({exc.strerror or exc}); start one first (`rerun`, or `rerun --serve-web` on a "
            "machine without a display) or run without --rerun-live") from None


def run_realtime(induction: Induction, *, speed: float = 1.0, paced: bool = True,
                 live_url: str | None = None) -> tuple[Trajectory, Pacing]:
    """One induction through the simulator's loop, each step paced to the wall clock
    (``speed`` simulated seconds per wall second), streamed to a rerun viewer at
    ``live_url`` if given. Returns the run, as :func:`cervixmj.simulate` would, and its
    pacing. A failed run raises its RuntimeError."""
    if not (speed > 0.0 and np.isfinite(speed)):
        raise ParameterError(f"--realtime-speed {speed!r}: must be a positive number")
    live = None
    if live_url is not None:
        p, variant = induction.params, induction.variant
        live = LiveViewer(live_url, simulation.Layout(variant, p, variant.build(p)), p)
    rows = simulation.stepwise([induction], Single)
    last: list[np.ndarray] = []

    def times() -> Iterator[float]:
        while True:
            try:
                row = next(rows)
            except StopIteration as end:
                return end.value
            last[:] = [row[0]]
            yield float(row[0, 0])

    def on_step(t_s: float) -> None:
        if live is not None:
            live.log(last[0])

    try:
        pacing, results = pace(times(), speed=speed, paced=paced, on_step=on_step)
    finally:
        if live is not None:
            live.close()
    (result,) = results  # type: ignore[misc]
    if isinstance(result, Exception):
        raise result
    result.summary.update(pacing.report())
    return result, pacing


def simulator(speed: float = 1.0, live_url: str | None = None,
              report: Callable[[str], None] = print) -> Callable[[Induction], Trajectory]:
    """A ``simulator(induction)`` for ``phantom.run_accelerated`` that plays
    the run in real time (``cervixmj phantom --realtime``) and reports its pacing. The
    viewer, if any, is checked now, before anything runs."""
    if not (isinstance(speed, int | float) and 0.0 < speed <= 1000.0):
        raise ParameterError(f"--realtime-speed {speed!r}: must be in (0, 1000]")
    if live_url is not None:
        check_viewer(live_url)

    def play(induction: Induction) -> Trajectory:
        run, pacing = run_realtime(induction, speed=speed, live_url=live_url)
        report(pacing.line())
        return run

    return play
