"""Wall time of a training video: one full-model simulation plus all frames and the encode.

    .venv/bin/python benchmarks/bench_render.py [--repeats 3]

The issue's case is a 30 s, 30 fps, 640x480 video of a full induction; 1280x720 is reported
too. Software rendering (Mesa EGL) on this machine's 2 cores.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import cervixmj  # noqa: F401  (sets MUJOCO_GL=egl before mujoco loads)
from cervixmj import render, simulate
from cervixmj.params import defaults


def one_video(size: tuple[int, int], out: Path) -> tuple[float, float, float]:
    p = defaults("full")
    t0 = time.perf_counter()
    traj = simulate(p, "pin", "full")
    t1 = time.perf_counter()
    frames = render.render_frames(traj, seconds=30, fps=30, size=size)
    t2 = time.perf_counter()
    render.write(frames, out, "mp4", 30)
    t3 = time.perf_counter()
    return t1 - t0, t2 - t1, t3 - t2


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for size in ((640, 480), (1280, 720)):
            runs = [one_video(size, Path(tmp) / "v.mp4") for _ in range(args.repeats)]
            sim, frames, encode = (statistics.median(r[i] for r in runs) for i in range(3))
            print(f"{size[0]}x{size[1]}, 900 frames, median of {args.repeats}: total "
                  f"{sim + frames + encode:5.1f} s (simulate {sim:4.2f} s, render {frames:5.1f} s "
                  f"= {1000 * frames / 900:4.1f} ms/frame, encode {encode:4.1f} s)")


if __name__ == "__main__":
    main()
