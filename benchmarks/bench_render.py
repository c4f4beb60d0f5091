"""Wall time of a training video: one full-model simulation plus all frames and the encode,
in one process and split over worker processes (whose frames must be the same bit for bit).

    .venv/bin/python benchmarks/bench_render.py [--repeats 3] [--sizes 640x480,1280x720]
        [--workers 1,2] [--camera sagittal] [--plain]

The issue's case is a 30 s, 30 fps, 640x480 video of a full induction; 1280x720 is reported
too. ``--plain`` renders what the video showed before the anatomy (the arms under a thin
covering, no labels, gauge or inset); the default is what ``cervixmj render`` makes now.
Software rendering (Mesa EGL) on this machine's cores.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import statistics
import tempfile
import time
from pathlib import Path

import cervixmj  # noqa: F401  (sets MUJOCO_GL=egl before mujoco loads)
from cervixmj import render, simulate
from cervixmj.params import defaults


def one_video(size: tuple[int, int], out: Path, camera: str, extras: render.Extras,
              workers: int) -> tuple[tuple[float, float, float], str]:
    """(simulate, render, encode) seconds, and a digest of the frames."""
    p = defaults("full")
    t0 = time.perf_counter()
    with render.start_workers(900, workers) as pool:  # as cervixmj render: they start first
        traj = simulate(p, "pin", "full")
        t1 = time.perf_counter()
        frames = render.render_frames(traj, seconds=30, fps=30, size=size, camera_name=camera,
                                      extras=extras, workers=pool)
    t2 = time.perf_counter()
    render.write(frames, out, "mp4", 30)
    t3 = time.perf_counter()
    return (t1 - t0, t2 - t1, t3 - t2), hashlib.blake2b(frames.data, digest_size=16).hexdigest()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--sizes", default="640x480,1280x720")
    ap.add_argument("--workers", default=f"1,{os.cpu_count() or 1}")
    ap.add_argument("--camera", default="sagittal", choices=render.CAMERAS)
    ap.add_argument("--plain", action="store_true", help="the video as it was before the anatomy")
    args = ap.parse_args()
    off = dict(anatomy=False, labels=False, gauge=False, inset=False) if args.plain else {}
    extras = render.Extras(**off)
    sizes = [tuple(int(v) for v in s.split("x")) for s in args.sizes.split(",")]
    workers = [int(w) for w in args.workers.split(",")]
    print(f"camera {args.camera}, {'plain' if args.plain else 'all extras'}; load average "
          f"{os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory() as tmp:
        for size in sizes:
            digests = set()
            for n in workers:
                runs = []
                for _ in range(args.repeats):  # the worker counts in turns would mix warm-up in
                    times, digest = one_video(size, Path(tmp) / "v.mp4", args.camera, extras, n)
                    runs.append(times)
                    digests.add(digest)
                sim, frames, encode = (statistics.median(r[i] for r in runs) for i in range(3))
                totals = sorted(sum(r) for r in runs)
                print(f"{size[0]}x{size[1]}, 900 frames, {n} process{'es' if n > 1 else ''}, "
                      f"median of {args.repeats}: total {sim + frames + encode:5.1f} s (runs "
                      f"{', '.join(f'{t:.1f}' for t in totals)}; simulate {sim:4.2f} s, render "
                      f"{frames:5.1f} s = {1000 * frames / 900:4.1f} ms/frame, encode {encode:4.1f} s)",
                      flush=True)
            print(f"  frames identical across {workers} processes: {len(digests) == 1}")


if __name__ == "__main__":
    main()
