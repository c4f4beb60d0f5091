"""Off-screen training videos: one simulation, then MuJoCo's Renderer on its recorded states.

The induction is simulated once; each frame then only sets the recorded joint positions
(interpolated to the frame's time) and runs MuJoCo's kinematics, so a 30 s video of a 6 h
induction costs one simulation and 900 renders. Frames show the arms, the balloon, the
canal and a smooth tissue surface through the four arms (the paper's "compliant covering",
drawn as triangles added to the scene), with a text overlay a trainee can read.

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

from cervixmj.model import arm_suffixes, full_spec, quarter_spec
from cervixmj.params import Params
from cervixmj.simulation import interpolate_qpos
from cervixmj.trajectory import Trajectory

CAMERAS = ("oblique", "side", "below", "cutaway")
TISSUE_RGBA = np.array([0.86, 0.52, 0.52, 1.0], dtype=np.float32)
OPENING_RGBA = np.array([0.25, 0.05, 0.08, 1.0], dtype=np.float32)
N_AZIMUTH, N_ALONG = 32, 4  # tissue surface resolution: 192 triangles, ~15 ms a frame


class RenderError(RuntimeError):
    """Rendering is not possible here (no OpenGL backend, no encoder)."""


def camera(name: str, p: Params) -> mujoco.MjvCamera:
    """Free cameras around the os, framed on the cervix width (l + s_init)."""
    if name not in CAMERAS:
        raise ValueError(f"camera {name!r}: must be one of {', '.join(CAMERAS)}")
    r = p.wall_thickness_m + p.initial_opening_m
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = [0.0, 0.0, 0.05 * r]
    azimuth, elevation, distance = {"oblique": (135.0, -28.0, 6.2), "side": (90.0, -4.0, 6.0),
                                     "below": (135.0, 62.0, 5.4), "cutaway": (90.0, -18.0, 5.6)}[name]
    cam.azimuth, cam.elevation, cam.distance = azimuth, elevation, distance * r
    return cam


def _scene_spec(p: Params, model: str) -> mujoco.MjSpec:
    """The simulated model plus what only the camera needs: soft lights, no shadows."""
    spec = full_spec(p) if model == "full" else quarter_spec(p)
    spec.worldbody.add_light(name="key", pos=[0.15, -0.15, 0.25], dir=[-0.5, 0.5, -0.8],
                             diffuse=[0.6, 0.6, 0.6], castshadow=False)
    spec.worldbody.add_light(name="fill", pos=[-0.15, 0.1, -0.2], dir=[0.5, -0.3, 0.8],
                             diffuse=[0.3, 0.3, 0.35], castshadow=False)
    spec.visual.headlight.ambient = [0.25, 0.25, 0.25]
    for light in spec.lights:
        light.castshadow = False  # shadows cost 4x the frame time in software rendering
    return spec


def frame_times(end_time_s: float, seconds: float, fps: int) -> np.ndarray:
    """Induction time of each frame: the whole run compressed into the video."""
    n = max(int(round(seconds * fps)), 1)
    return np.linspace(0.0, end_time_s, n)


def surface_points(p: Params, theta: Sequence[float]) -> np.ndarray:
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


def _add_triangle(scene: mujoco.MjvScene, a, b, c, rgba) -> None:
    if scene.ngeom >= scene.maxgeom:
        return
    e1, e2 = b - a, c - a
    n = np.cross(e1, e2)
    norm = np.linalg.norm(n)
    if norm < 1e-12:
        return
    g = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_TRIANGLE, np.ones(3), a,
                        np.column_stack([e1, e2, n / norm]).ravel(), rgba)
    scene.ngeom += 1


def _add_capsule(scene: mujoco.MjvScene, a, b, radius: float, rgba) -> None:
    if scene.ngeom >= scene.maxgeom:
        return
    g = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3),
                        np.eye(3).ravel(), rgba)
    mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_CAPSULE, radius, a, b)
    scene.ngeom += 1


def add_tissue(scene: mujoco.MjvScene, p: Params, theta: Sequence[float], cutaway: bool,
               camera_azimuth_deg: float) -> None:
    """The smooth covering and the opening's rim; ``cutaway`` leaves out the half facing
    the camera so that the balloon inside stays visible."""
    pts = surface_points(p, theta)
    facing = _camera_side(camera_azimuth_deg)
    for i in range(N_AZIMUTH):
        j = (i + 1) % N_AZIMUTH
        mid_phi = 2.0 * math.pi * (i + 0.5) / N_AZIMUTH
        if cutaway and math.cos(mid_phi - facing) > -0.05:
            continue
        for k in range(N_ALONG - 1):
            a, b, c, d = pts[i, k], pts[j, k], pts[j, k + 1], pts[i, k + 1]
            _add_triangle(scene, a, d, c, TISSUE_RGBA)  # wound so the normal faces outwards
            _add_triangle(scene, a, c, b, TISSUE_RGBA)
        _add_capsule(scene, pts[i, -1], pts[j, -1], 0.0006, OPENING_RGBA)


def _camera_side(azimuth_deg: float) -> float:
    """Azimuth (rad) of the side the camera looks from: it sits behind its view direction."""
    return math.radians(azimuth_deg + 180.0)


def _hide_near_arm(m: mujoco.MjModel, azimuth_deg: float) -> None:
    """Cutaway: make the arm on the camera's side invisible, so the canal is in view."""
    side = _camera_side(azimuth_deg)
    for k, suffix in enumerate(arm_suffixes()):
        if math.cos(math.radians(90.0 * k) - side) > 0.5:
            body = m.body("arm" + suffix).id
            m.geom_rgba[m.geom_bodyid == body, 3] = 0.0


def add_catheter(scene: mujoco.MjvScene, balloon_pos: np.ndarray, p: Params) -> None:
    """The catheter shaft, from the balloon down through the canal and out of it."""
    end = np.array([0.0, 0.0, -p.cervix_length_cm / 100.0 - 0.02])
    _add_capsule(scene, balloon_pos, end, 0.0012, np.array([0.92, 0.92, 0.88, 1.0], np.float32))


def _hm(seconds: float) -> str:
    minutes = int(round(seconds / 60.0))
    return f"{minutes // 60}:{minutes % 60:02d}"


def overlay_lines(traj: Trajectory, t: float) -> list[str]:
    """The trainee's read-out: elapsed time, dilation, effacement, the balloon's state."""
    cols, s = traj.columns, traj.summary
    times = cols["time_s"]
    dil = float(np.interp(t, times, cols["dilation_cm"]))
    eff = float(np.interp(t, times, cols["effacement_cm"]))
    lines = [f"Induction time  {_hm(t)} h:mm", f"Dilation  {dil:4.2f} cm    Effacement  {eff:4.2f} cm"]
    if "balloon_z_cm" in cols:
        z0, z = cols["balloon_z_cm"][0], float(np.interp(t, times, cols["balloon_z_cm"]))
        expelled = s.get("expulsion_time_h")
        if expelled is not None and t >= expelled * 3600.0 - 1e-6:
            state = f"Balloon expelled at {_hm(expelled * 3600.0)}"
        elif z0 - z > 0.5:
            state = f"Balloon descending: {z0 - z:3.1f} cm below the start"
        else:
            state = "Balloon pressing on the inner os"
        lines.append(state)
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


def render_frames(traj: Trajectory, p: Params, model: str, *, seconds: float = 30.0,
                  fps: int = 30, size: tuple[int, int] = (1280, 720), camera_name: str = "oblique",
                  progress: Callable[[int, int], None] | None = None) -> np.ndarray:
    """All frames (n x height x width x 3, uint8) of a recorded induction."""
    if traj.qpos is None:
        raise ValueError("render_frames needs an engine trajectory (cervixmj.simulate)")
    width, height = size
    spec = _scene_spec(p, model)
    spec.visual.global_.offwidth = max(width, 640)
    spec.visual.global_.offheight = max(height, 480)
    m = spec.compile()
    d = mujoco.MjData(m)
    try:
        renderer = mujoco.Renderer(m, height, width, max_geom=4000)
    except Exception as exc:  # EGL/OSMesa/GLFW failures surface as various errors
        raise RenderError(
            f"no OpenGL backend (MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}): {exc}. Set "
            "MUJOCO_GL=egl (or osmesa, glfw) before mujoco is first imported") from None
    cam = camera(camera_name, p)
    if camera_name == "cutaway" and model == "full":
        _hide_near_arm(m, cam.azimuth)
    opt = mujoco.MjvOption()
    opt.geomgroup[2] = 0  # contact plates and the uterine segment: drawn as the smooth tissue
    opt.sitegroup[:] = 0
    balloon = m.body("balloon").id if model == "full" and p.traction_mode == "balloon" else -1
    r1 = [m.jnt_qposadr[m.joint("R1" + s).id] for s in (arm_suffixes() if model == "full" else [""])]
    times = frame_times(traj.summary["end_time_h"] * 3600.0, seconds, fps)
    overlay = _Overlay(width)
    backdrop = _backdrop(height, width)
    frames = np.empty((len(times), height, width, 3), dtype=np.uint8)
    with renderer:
        for n, t in enumerate(times):
            d.qpos[:] = interpolate_qpos(m, traj["time_s"], traj.qpos, t)
            mujoco.mj_kinematics(m, d)
            renderer.update_scene(d, cam, opt)
            add_tissue(renderer.scene, p, d.qpos[r1], camera_name == "cutaway", cam.azimuth)
            if balloon >= 0:
                add_catheter(renderer.scene, d.xpos[balloon], p)
            image = renderer.render()
            background = ~image.any(axis=2)
            image[background] = backdrop[background]
            frames[n] = overlay.draw(image, overlay_lines(traj, t), t / times[-1])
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
        for n, frame in enumerate(frames):
            mediapy.write_image(out / f"frame_{n:05d}.png", frame)
        return out
    import imageio_ffmpeg

    mediapy.set_ffmpeg(imageio_ffmpeg.get_ffmpeg_exe())
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.stem}.tmp{out.suffix}")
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
