"""Wall time of a training video: one full-model simulation plus all frames and the encode,
in one process and split over worker processes (whose frames must be the same bit for bit).

    .venv/bin/python benchmarks/bench_render.py [--repeats 3] [--sizes 640x480,1280x720]
        [--workers 1,2] [--camera sagittal] [--plain] [--antialias]
    .venv/bin/python benchmarks/bench_render.py --against REV [--rounds 2] ...

The issue's case is a 30 s, 30 fps, 640x480 video of a full induction; 1280x720 is reported
too. ``--plain`` renders what the video showed before the anatomy (the arms under a thin
covering, no labels, gauge or inset); the default is what ``cervixmj render`` makes now;
``--antialias`` adds its 4x multisampling.
``--against REV`` renders that git revision's video (checked out in a temporary worktree:
the same cases where it has worker processes, else its default video in one process) and
this tree's in turns, so that both see the same machine: on a
shared machine absolute times drift, the ratios are the numbers to compare. Software
rendering (Mesa EGL) on this machine's cores.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

import mediapy  # noqa: F401  (imported before any timing: render.write imports it)
from turns import THIS_TREE, in_turns, simulate

import cervixmj  # noqa: F401  (sets MUJOCO_GL=egl before mujoco loads)
from cervixmj import render
from cervixmj.params import defaults

CURRENT = hasattr(render, "Workers")  # False when run against an older tree


def one_video(size: tuple[int, int], out: Path, camera: str, plain: bool, antialias: bool,
              workers: int, seconds: float) -> tuple[tuple[float, float, float], str]:
    """(simulate, render, encode) seconds, and a digest of the frames."""
    p = defaults("full")
    t0 = time.perf_counter()
    if not CURRENT:  # an older tree: its own default video, one process
        traj = simulate(p, "pin", "full")
        t1 = time.perf_counter()
        frames = render.render_frames(traj, seconds=seconds, fps=30, size=size)
    else:
        off = dict(anatomy=False, labels=False, gauge=False, inset=False) if plain else {}
        with render.start_workers(render.frame_count(seconds, 30), workers) as pool:
            traj = simulate(p, "pin", "full")  # (as cervixmj render: the workers start first)
            t1 = time.perf_counter()
            frames = render.render_frames(traj, seconds=seconds, fps=30, size=size,
                                          camera_name=camera,
                                          extras=render.Extras(**off, antialias=antialias),
                                          workers=pool)
    t2 = time.perf_counter()
    render.write(frames, out, "mp4", 30)
    t3 = time.perf_counter()
    return (t1 - t0, t2 - t1, t3 - t2), hashlib.blake2b(frames.data, digest_size=16).hexdigest()


def measure(args: argparse.Namespace) -> dict[str, dict]:
    """Per case (size and processes): the median seconds of each stage, every run's total,
    and the frames' digests."""
    sizes = [tuple(int(v) for v in s.split("x")) for s in args.sizes.split(",")]
    n_frames = round(30 * args.seconds)
    workers = [render.processes_for(n_frames, int(w)) for w in args.workers.split(",")] \
        if CURRENT else [1]
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for size in sizes:
            for n in dict.fromkeys(workers):  # (a short video may use fewer processes)
                runs, digests = [], set()
                for _ in range(args.repeats):
                    times, digest = one_video(size, Path(tmp) / "v.mp4", args.camera, args.plain,
                                              args.antialias, n, args.seconds)
                    runs.append(times)
                    digests.add(digest)
                med = [statistics.median(r[i] for r in runs) for i in range(3)]
                out[f"{size[0]}x{size[1]}, {n} process{'es' if n > 1 else ''}"] = {
                    "simulate_s": med[0], "render_s": med[1], "encode_s": med[2],
                    "totals_s": sorted(sum(r) for r in runs), "digests": sorted(digests)}
    return out


def print_cases(m: dict[str, dict], repeats: int, n_frames: int) -> None:
    for name, c in m.items():
        total = c["simulate_s"] + c["render_s"] + c["encode_s"]
        print(f"{name}, {n_frames} frames, median of {repeats}: total {total:5.1f} s (runs "
              f"{', '.join(f'{t:.1f}' for t in c['totals_s'])}; simulate {c['simulate_s']:4.2f} s, "
              f"render {c['render_s']:5.1f} s = {1000 * c['render_s'] / n_frames:4.1f} ms/frame, "
              f"encode {c['encode_s']:4.1f} s)")
    for size in dict.fromkeys(name.split(",")[0] for name in m):
        digests = {d for name, c in m.items() if name.startswith(size + ",") for d in c["digests"]}
        print(f"  {size}: frames identical in every run and process count: {len(digests) == 1}")


def against(rev: str, args: argparse.Namespace) -> None:
    passed = ["--json", "--repeats", str(args.repeats), "--sizes", args.sizes, "--workers",
              args.workers, "--camera", args.camera, "--seconds", str(args.seconds)]
    passed += ["--plain"] if args.plain else []
    ours = ["--antialias"] if args.antialias else []  # (older trees always multisampled)
    got = in_turns(rev, __file__, lambda mine: passed + (ours if mine else []), args.rounds)
    print(f"{round(30 * args.seconds)} frames, simulate + render + encode, median over "
          f"{args.rounds} rounds x {args.repeats} runs, taken in turns; {rev}: the same case "
          f"where it has worker processes, else its default video in one process; this tree: "
          f"camera {args.camera}, "
          f"{'plain' if args.plain else 'all extras'}{', antialiased' if args.antialias else ''}")
    print(f"| case | {rev} [s] | this tree [s] | this tree / {rev} |")
    print("|---|---|---|---|")

    def total(runs: list[dict], name: str) -> float:
        return statistics.median(r[name]["simulate_s"] + r[name]["render_s"] + r[name]["encode_s"]
                                 for r in runs)

    for name in got[THIS_TREE][0]:
        size = name.split(",")[0]
        before = total(got[rev], name if name in got[rev][0] else f"{size}, 1 process")
        after = total(got[THIS_TREE], name)
        print(f"| {name} | {before:.1f} | {after:.1f} | {after / before:.2f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--sizes", default="640x480,1280x720")
    ap.add_argument("--workers", default=f"1,{os.cpu_count() or 1}")
    ap.add_argument("--camera", default="sagittal")
    ap.add_argument("--plain", action="store_true", help="the video as it was before the anatomy")
    ap.add_argument("--antialias", action="store_true", help="with 4x multisampling")
    ap.add_argument("--against", metavar="REV", help="also render this git revision's video, in turns")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--seconds", type=float, default=30.0, help="video length at 30 fps (default 30)")
    ap.add_argument("--json", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.against:
        against(args.against, args)
        return
    m = measure(args)
    if args.json:
        print(json.dumps(m))
        return
    print(f"camera {args.camera}, {'plain' if args.plain else 'all extras'}"
          f"{', antialiased' if args.antialias else ''}; load average "
          f"{os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print_cases(m, args.repeats, round(30 * args.seconds))


if __name__ == "__main__":
    main()
