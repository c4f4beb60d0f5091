"""The README's pictures of the full model, from real runs: the training video's frame strip,
the mechanism's frames and the balloon comparison plot.

    .venv/bin/python viz/readme_images.py [--out docs/images] [--only strip,frames,balloons]

``training_video_strip.png``: four frames (640x480 each) of the default video (sagittal
camera, anatomy, labels, gauge and cervicograph) at the start, 2 h, 4 h and expulsion.
``full_model_frames.png`` (640x400 each): the mechanism alone, the closed os at the start
and the balloon descending at 4 h (oblique camera), and the cutaway view at expulsion.
``balloons.png`` is what ``cervixmj balloons`` draws on the defaults.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import mediapy
import numpy as np

import cervixmj  # noqa: F401  (sets MUJOCO_GL=egl before mujoco loads)
from cervixmj import balloons, render, simulate
from cervixmj.induction import Induction
from cervixmj.params import defaults

PICTURES = ("strip", "frames", "balloons")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/images")
    ap.add_argument("--only", default=",".join(PICTURES), help="which pictures, comma-separated")
    args = ap.parse_args()
    out, only = Path(args.out), set(args.only.split(","))
    run = simulate(Induction(defaults("full"), "pin", "full"))
    end = run.summary["expulsion_time_h"] * 3600.0
    if "strip" in only:
        frames = render.render_frames(run, size=(640, 480), times=[0.0, 2 * 3600.0, 4 * 3600.0, end])
        mediapy.write_image(out / "training_video_strip.png", np.concatenate(list(frames), axis=1))
    if "frames" in only:
        plain = render.Extras(anatomy=False, labels=False, gauge=False, inset=False)
        stills = [render.render_frames(run, size=(640, 400), camera_name=camera, times=[t],
                                       extras=plain)[0]
                  for camera, t in (("oblique", 0.0), ("oblique", 4 * 3600.0), ("cutaway", end))]
        mediapy.write_image(out / "full_model_frames.png", np.concatenate(stills, axis=1))
    if "balloons" in only:
        with tempfile.TemporaryDirectory() as tmp:
            geometries, tractions, tissue_laws = balloons.plan(None)
            print(balloons.run_all(Induction(defaults("full")), geometries, tractions, tmp,
                                   tissue_laws=tissue_laws))
            (out / "balloons.png").write_bytes((Path(tmp) / "balloons.png").read_bytes())
    print(f"wrote {', '.join(sorted(only))} into {out}")


if __name__ == "__main__":
    main()
