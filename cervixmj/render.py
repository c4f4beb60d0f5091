"""Off-screen training videos: one simulation, then MuJoCo's Renderer on its recorded states.

The induction is simulated once (or read back with ``cervixmj.load_run``); each frame then
only sets the recorded joint positions (interpolated to the frame's time) and runs MuJoCo's
kinematics, so a 30 s video of a 6 h induction costs one simulation and 900 renders. The
scene is the model variant's scene file (models/scene_*.xml: lights and the named
cameras), built with the run's own parameters and device; frames show the arms, the
device (which draws its own extras), the canal and a smooth tissue surface through the
arms (the paper's "compliant covering", drawn as triangles added to the scene), with a
text overlay a trainee can read.

OpenGL: MuJoCo picks its backend from ``MUJOCO_GL`` when it is first imported; importing
cervixmj first makes that ``egl`` on Linux (cervixmj/__init__.py). :class:`RenderError`
says so in one line when no backend can be created.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path

import mujoco
import numpy as np
from PIL import Image, ImageDraw, ImageFont

from cervixmj import devices, variants
from cervixmj.drawing import add_capsule, add_triangle, hours_minutes
from cervixmj.model import compile_spec
from cervixmj.outputs import temp_name
from cervixmj.simulation import interpolate_qpos
from cervixmj.trajectory import Trajectory

CAMERAS = ("oblique", "side", "below", "cutaway")
TISSUE_RGBA = np.array([0.86, 0.52, 0.52, 1.0], dtype=np.float32)
OPENING_RGBA = np.array([0.25, 0.05, 0.08, 1.0], dtype=np.float32)
N_AZIMUTH, N_ALONG = 32, 4  # tissue surface resolution: 192 triangles, ~15 ms a frame


class RenderError(RuntimeError):
    """Rendering is not possible here (no OpenGL backend, no encoder)."""


#: The cervix width r = l + s_init (Table 1) the scene files' cameras are placed for.
SCENE_WIDTH_M = 0.0225
CUTAWAY = "cutaway"  # the camera whose near half of the tissue and near arms are left out


def _scene(p, variant: variants.Variant, size: tuple[int, int]) -> mujoco.MjModel:
    """The run's model in its variant's scene, cameras scaled to this cervix's width."""
    spec = variant.spec(p, scene=True)
    scale = (p.wall_thickness_m + p.initial_opening_m) / SCENE_WIDTH_M
    for cam in spec.cameras:
        cam.pos = [scale * x for x in cam.pos]
    spec.visual.global_.offwidth = max(size[0], 640)
    spec.visual.global_.offheight = max(size[1], 480)
    return compile_spec(spec)


def _camera_side(m: mujoco.MjModel, camera_name: str) -> float:
    """Azimuth (rad) of the side the camera looks from."""
    x, y, _ = m.cam_pos0[m.camera(camera_name).id]
    return math.atan2(y, x)


def frame_times(end_time_s: float, seconds: float, fps: int) -> np.ndarray:
    """Induction time of each frame: the whole run compressed into the video."""
    n = max(int(round(seconds * fps)), 1)
    return np.linspace(0.0, end_time_s, n)


def surface_points(p, theta: Sequence[float]) -> np.ndarray:
    """Grid (azimuth x along-the-wall x 3) of the tissue surface through the arms.

    Arm k sits at azimuth 90k degrees with R1 angle theta[k]; between arms the angle is
    interpolated periodically (a Fourier series through the four values), so the surface
    is smooth and passes through every arm exactly. One arm: a surface of revolution.
    """
    l, s0 = p.wall_thickness_m, p.initial_opening_m
    phi = np.linspace(0.0, 2.0 * math.pi, N_AZIMUTH, endpoint=False)
    th = np.asarray(theta, dtype=float)
    if th.size == 4:
        c = np.fft.rfft(th) / 4.0  # exact trigonometric interpolation through 4 samples
        tphi = (c[0].real + 2 * (c[1] * np.exp(1j * phi)).real
                + c[2].real * np.cos(2 * phi))
    else:
        tphi = np.full_like(phi, th.mean())
    u = np.linspace(0.0, 1.0, N_ALONG)[None, :]
    radius = (l + s0) - u * l * np.cos(tphi)[:, None]  # anchor at l + s0, tip at s0 + l(1-cos)
    z = -u * l * np.sin(tphi)[:, None]
    return np.stack([radius * np.cos(phi)[:, None], radius * np.sin(phi)[:, None], z], axis=-1)


def add_tissue(scene: mujoco.MjvScene, p, theta: Sequence[float], cutaway: bool,
               facing: float) -> None:
    """The smooth covering and the opening's rim; ``cutaway`` leaves out the half facing
    the camera (which looks from azimuth ``facing``, rad) so that the device inside stays
    visible."""
    pts = surface_points(p, theta)
    for i in range(N_AZIMUTH):
        j = (i + 1) % N_AZIMUTH
        mid_phi = 2.0 * math.pi * (i + 0.5) / N_AZIMUTH
        if cutaway and math.cos(mid_phi - facing) > -0.05:
            continue
        for k in range(N_ALONG - 1):
            a, b, c, d = pts[i, k], pts[j, k], pts[j, k + 1], pts[i, k + 1]
            add_triangle(scene, a, d, c, TISSUE_RGBA)  # wound so the normal faces outwards
            add_triangle(scene, a, c, b, TISSUE_RGBA)
        add_capsule(scene, pts[i, -1], pts[j, -1], 0.0006, OPENING_RGBA)


def _hide_near_arms(m: mujoco.MjModel, variant: variants.Variant, side: float) -> None:
    """Cutaway: make the arms on the camera's side invisible, so the canal is in view."""
    for azimuth, suffix in zip(variant.arm_azimuth_deg, variant.arm_suffixes):
        if math.cos(math.radians(azimuth) - side) > 0.5:
            body = m.body("arm" + suffix).id
            m.geom_rgba[m.geom_bodyid == body, 3] = 0.0


def overlay_lines(run: Trajectory, t: float) -> list[str]:
    """The trainee's read-out: elapsed time, dilation, effacement, the device's state."""
    cols = run.columns
    times = cols["time_s"]
    dil = float(np.interp(t, times, cols["dilation_cm"]))
    eff = float(np.interp(t, times, cols["effacement_cm"]))
    lines = [f"Induction time  {hours_minutes(t)} h:mm",
             f"Dilation  {dil:4.2f} cm    Effacement  {eff:4.2f} cm"]
    device_line = devices.get(run.device).overlay(run, t)
    if device_line is not None:
        lines.append(device_line)
    return lines


def _backdrop(height: int, width: int) -> np.ndarray:
    """A vertical blue-grey gradient for the empty background (a skybox costs 60 % more
    render time in software GL); every lit pixel has ambient light, so only the cleared
    background is exactly black."""
    top, bottom = np.array([72, 82, 98]), np.array([10, 12, 18])
    w = np.linspace(0.0, 1.0, height)[:, None, None]
    return np.broadcast_to(((1 - w) * top + w * bottom).astype(np.uint8), (height, width, 3))


class _Overlay:
    def __init__(self, width: int):
        size = max(12, width // 48)
        try:
            self.font = ImageFont.load_default(size=size)
        except TypeError:  # Pillow < 10.1 has one fixed bitmap font
            self.font = ImageFont.load_default()
        self.pad, self.line = size // 2, int(size * 1.35)

    def draw(self, frame: np.ndarray, lines: list[str], progress: float) -> np.ndarray:
        img = Image.fromarray(frame)
        draw = ImageDraw.Draw(img, "RGBA")
        w = max(draw.textlength(text, font=self.font) for text in lines)
        box = (self.pad, self.pad, int(3 * self.pad + w), 2 * self.pad + self.line * len(lines))
        draw.rectangle(box, fill=(0, 0, 0, 150))
        for n, text in enumerate(lines):
            draw.text((2 * self.pad, self.pad * 1.5 + n * self.line), text, font=self.font,
                      fill=(255, 255, 255, 255))
        # A thin timeline along the bottom edge: how far into the induction this frame is.
        h = frame.shape[0]
        draw.rectangle((0, h - self.pad // 2 - 2, int(progress * frame.shape[1]), h),
                       fill=(240, 200, 90, 220))
        return np.asarray(img)


def render_frames(run: Trajectory, *, seconds: float = 30.0, fps: int = 30,
                  size: tuple[int, int] = (1280, 720), camera_name: str = "oblique",
                  progress: Callable[[int, int], None] | None = None,
                  times: np.ndarray | None = None) -> np.ndarray:
    """All frames (n x height x width x 3, uint8) of a recorded induction (an engine run,
    fresh or read back with ``cervixmj.load_run``); ``times`` (induction seconds) replaces
    the video's even spacing, for stills."""
    if run.qpos is None:
        raise ValueError("render_frames needs an engine trajectory (cervixmj.simulate)")
    if camera_name not in CAMERAS:
        raise ValueError(f"camera {camera_name!r}: must be one of {', '.join(CAMERAS)}")
    p, variant, device = run.params, variants.get(run.model), devices.get(run.device)
    width, height = size
    m = _scene(p, variant, size)
    d = mujoco.MjData(m)
    try:
        renderer = mujoco.Renderer(m, height, width, max_geom=4000)
    except Exception as exc:  # EGL/OSMesa/GLFW failures surface as various errors
        raise RenderError(
            f"no OpenGL backend (MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}): {exc}. Set "
            "MUJOCO_GL=egl (or osmesa, glfw) before mujoco is first imported") from None
    side, cutaway = _camera_side(m, camera_name), camera_name == CUTAWAY
    if cutaway:
        _hide_near_arms(m, variant, side)
    opt = mujoco.MjvOption()
    opt.geomgroup[2] = 0  # contact plates and the uterine segment: drawn as the smooth tissue
    opt.sitegroup[:] = 0
    r1 = [m.jnt_qposadr[m.joint("R1" + s).id] for s in variant.arm_suffixes]
    end_s = run.summary["end_time_h"] * 3600.0
    times = frame_times(end_s, seconds, fps) if times is None else np.asarray(times, dtype=float)
    overlay = _Overlay(width)
    backdrop = _backdrop(height, width)
    frames = np.empty((len(times), height, width, 3), dtype=np.uint8)
    with renderer:
        for n, t in enumerate(times):
            d.qpos[:] = interpolate_qpos(m, run["time_s"], run.qpos, t)
            mujoco.mj_kinematics(m, d)
            mujoco.mj_camlight(m, d)  # the scene's fixed cameras and lights
            renderer.update_scene(d, camera_name, opt)
            add_tissue(renderer.scene, p, d.qpos[r1], cutaway, side)
            device.draw(renderer.scene, m, d, p)
            image = renderer.render()
            background = ~image.any(axis=2)
            image[background] = backdrop[background]
            frames[n] = overlay.draw(image, overlay_lines(run, t), t / end_s if end_s else 1.0)
            if progress is not None:
                progress(n + 1, len(times))
    return frames


def write(frames: np.ndarray, out: str | Path, fmt: str, fps: int) -> Path:
    """MP4 (H.264) or GIF with mediapy, or a folder of PNGs; written under a temporary name
    and renamed, so a failed encode leaves nothing half-written."""
    import mediapy

    out = Path(out)
    if fmt == "frames":
        out.mkdir(parents=True, exist_ok=True)
        for old in out.glob("frame_*.png"):  # a previous render's frames would mix in
            old.unlink()
        for n, frame in enumerate(frames):
            mediapy.write_image(out / f"frame_{n:05d}.png", frame)
        return out
    import imageio_ffmpeg

    mediapy.set_ffmpeg(imageio_ffmpeg.get_ffmpeg_exe())
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_name(out)
    try:
        if fmt == "gif":
            mediapy.write_video(tmp, frames, fps=fps, codec="gif")
        else:
            mediapy.write_video(tmp, frames, fps=fps, codec="h264")
        os.replace(tmp, out)
    except Exception as exc:
        tmp.unlink(missing_ok=True)
        raise RenderError(f"could not encode {out.name}: {exc}") from None
    return out
