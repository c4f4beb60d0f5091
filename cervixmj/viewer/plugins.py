"""The live viewer's two MuJoCo Studio plugins and the messages between them.

:class:`InductionSim` runs on Studio's simulation thread: it owns the run (stepped live
through the project's loop, or a saved one), plays it at the chosen compression and puts
the shown state into Studio's data, which Studio streams to the browser. :class:`Panel`
runs on the viewer thread: the controls and the ImPlot plots, and, through scene.py, the
camera and the tissue surface.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import mujoco
import numpy as np
from mujoco.studio import messages, plugin
from mujoco.studio.dear_imgui import dear_imgui as imgui
from mujoco.studio.implot import implot

from cervixmj import devices
from cervixmj.drawing import hours_minutes
from cervixmj.induction import Induction
from cervixmj.model import compile_spec
from cervixmj.parameter import ParameterError, Slider, one_line
from cervixmj.params import PARAMS, Params
from cervixmj.trajectory import Trajectory
from cervixmj.viewer.playback import COMPRESSION_H_PER_S, Live, Player, Saved
from cervixmj.viewer.scene import Overlay, aim

FRAME_S = 1.0 / 60.0  # the sim thread's pace: one shown state per browser frame
STEP_BUDGET = 0.6  # of a frame, at most, stepping the run (the viewer thread needs the rest)
#: Rendering the browser leaves out: shadows, reflections, skybox, haze, post-processing
#: (the training videos leave out shadows for the same reason: software GL, models/scene_*.xml).
CHEAP_RENDERING = (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION,
                   mujoco.mjtRndFlag.mjRND_SKYBOX, mujoco.mjtRndFlag.mjRND_HAZE,
                   mujoco.mjtRndFlag.mjRND_POST_PROCESSING)
PLOT_POINTS = 800  # at most this many points per curve (a 10 h run has 3600 steps)


# --- messages -------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class InductionSnapshot(messages.Snapshot):
    """Sim -> viewer, every frame: what the panels show. ``history`` holds views of the
    run's rows so far (playback.History.view)."""

    history: dict[str, np.ndarray]
    shown_s: float
    playing: bool
    compression_h_per_s: float
    status: str
    induction: Induction  # the run shown
    live: bool  # a live run: the controls restart it (a saved run has none)
    refused: str  # why the last restart was refused, or ''


@dataclasses.dataclass(frozen=True)
class PlayEvent(messages.Event):
    playing: bool


@dataclasses.dataclass(frozen=True)
class CompressionSnapshot(messages.Snapshot):
    h_per_s: float


@dataclasses.dataclass(frozen=True)
class SeekSnapshot(messages.Snapshot):
    """Pause and show this time (the scrub slider; latest wins while it is dragged)."""

    time_s: float


@dataclasses.dataclass(frozen=True)
class RestartEvent(messages.Event):
    """Start the run again with these parameter values (name, value)."""

    changes: tuple[tuple[str, Any], ...] = ()


# --- simulation side ------------------------------------------------------------------
def shown_model(induction: Induction) -> mujoco.MjModel:
    """The variant's scene (lights, cameras) around the induction's model, device included."""
    return compile_spec(induction.variant.spec(induction.params, scene=True))


class InductionSim(plugin.SimPlugin):
    """Steps (or replays) the induction and shows it; consumes Studio's StepEvent, so no
    other stepper runs."""

    def __init__(self, induction: Induction, compression_h_per_s: float,
                 run: Trajectory | None = None):
        self.induction, self.run = induction, run
        self.compression_h_per_s = compression_h_per_s
        self.player: Player | None = None
        self.refused = ""
        self._tick = time.perf_counter()

    def _start(self, induction: Induction) -> None:
        """(Re)start the run of ``induction``: a new model for the viewer, the run from 0."""
        shown = shown_model(induction)
        source = Saved(self.run) if self.run is not None else Live(induction, shown)
        playing = self.player is not None and (self.player.playing or self.player.finished)
        if self.player is not None:
            self.player.source.close()
        self.induction, self.player = induction, Player(source, self.compression_h_per_s)
        self.player.play(playing)
        self.handle.set_model(shown)

    @messages.handler
    def on_load_model(self, _: messages.LoadModelEvent) -> bool:
        self._start(self.induction)
        return True

    @messages.handler
    def on_step(self, event: messages.StepEvent) -> bool:
        now = time.perf_counter()
        wall, self._tick = min(now - self._tick, 0.25), now  # a stalled host slows, never jumps
        player = self.player
        if player is not None:
            player.tick(wall, STEP_BUDGET * FRAME_S)
            event.data.qpos[:] = player.history.qpos_at(event.model, player.shown_s)
            event.data.time = player.shown_s
            self.handle.send_to_viewer(InductionSnapshot(
                player.history.view(), player.shown_s, player.playing,
                player.compression_h_per_s, player.status(), self.induction,
                self.run is None, self.refused))
        time.sleep(max(0.001, FRAME_S - (time.perf_counter() - now)))
        return True

    @messages.handler
    def on_play(self, event: PlayEvent) -> None:
        if self.player is not None:
            self.player.play(event.playing)

    @messages.handler
    def on_compression(self, event: CompressionSnapshot) -> None:
        self.compression_h_per_s = event.h_per_s
        if self.player is not None:
            self.player.compression_h_per_s = event.h_per_s

    @messages.handler
    def on_seek(self, event: SeekSnapshot) -> None:
        if self.player is not None:
            self.player.seek(event.time_s)

    @messages.handler
    def on_restart(self, event: RestartEvent) -> None:
        if self.run is not None:
            return  # a saved run is shown as it was
        try:
            self._start(self.induction.with_params(**dict(event.changes)))
        except ParameterError as exc:
            self.refused = one_line(exc, 200)
        except Exception as exc:  # MuJoCo cannot compile it: the run shown goes on
            self.refused = f"the model cannot be built: {one_line(exc, 200)}"
        else:
            self.refused = ""

    @messages.handler
    def on_exit(self, _: messages.ExitEvent) -> None:
        if self.player is not None:
            self.player.source.close()


# --- viewer side ----------------------------------------------------------------------
#: The core parameters' sliders, after the device's own (``Device.sliders``).
CORE_SLIDERS = (Slider("traction_total_N", "traction", 0.0, 20.0, "%.2f N"),)


def sliders(p: Params) -> tuple[Slider, ...]:
    """The panel's sliders for the run of ``p``: its device's, then the core ones."""
    return (*devices.get(p.device).sliders, *CORE_SLIDERS)


def watching(viewer: Any) -> bool:
    """Whether a browser shows the scene yet: a /state stream is open on Studio's web
    server (WebViewer keeps it in ``_web_server``; mujoco 4.1). A native window, or a
    WebViewer without that attribute, shows it from its first frame."""
    server = getattr(viewer, "_web_server", None)
    return server is None or server.viewer_count > 0


class Panel(plugin.ViewerPlugin):
    """Controls, plots, camera and tissue surface of the live viewer."""

    def __init__(self, autoplay: bool = True):
        self.autoplay = autoplay  # start playing once a browser shows the scene
        self.snap: InductionSnapshot | None = None
        self.edits: dict[str, Any] = {}  # the controls' values, sent on release
        self.cutaway = False
        self._edited: Induction | None = None
        self._overlay: Overlay | None = None
        self._camera_set = False
        self._seeking: float | None = None

    # -- events ------------------------------------------------------------------------
    @messages.handler
    def on_post_model(self, event: messages.PostModelEvent) -> None:
        opt = self.viewer.vis_options
        opt.geomgroup[2] = 0  # contact plates and uterine segment: drawn as the smooth tissue
        opt.sitegroup[:] = 0
        flags = list(self.viewer.render_flags.flags)
        for flag in CHEAP_RENDERING:  # software WebGL draws several times faster without
            flags[flag] = 0
        self.viewer.render_flags.flags = flags
        self._overlay = None  # made again for this model with the next snapshot

    @messages.handler
    def on_snapshot(self, snap: InductionSnapshot) -> None:
        self.snap = snap
        p = snap.induction.params
        if snap.induction is not self._edited:  # a new run: the controls show its values
            self._edited = snap.induction
            self.edits = {s.name: getattr(p, s.name) for s in sliders(p)}
        if not self._camera_set:  # once: a restart keeps the view the user chose
            aim(self.viewer.camera, p)
            self._camera_set = True
        if self._overlay is None:
            self._overlay = Overlay(self.viewer.model, p, snap.induction.model)

    @messages.handler
    def on_update(self, _: messages.UpdateEvent) -> None:
        if self.snap is None:
            return
        if self.autoplay and watching(self.viewer):
            self.autoplay = False
            self.viewer.send_to_sim(PlayEvent(True))
        if self._overlay is not None:
            self._overlay.draw(self.viewer, self.snap.induction.params, self.cutaway)

    @messages.handler
    def on_build_gui(self, _: messages.BuildGuiEvent) -> None:
        if self.snap is None:
            return
        size = imgui.GetIO().DisplaySize
        self._controls_window(self.snap, size)
        self._plots_window(self.snap, size)

    # -- panels ------------------------------------------------------------------------
    def _controls_window(self, snap: InductionSnapshot, size: Any) -> None:
        imgui.SetNextWindowPos(imgui.Vec2(10, 10), imgui.Cond.FirstUseEver)
        imgui.SetNextWindowSize(imgui.Vec2(min(360.0, 0.32 * size.x), 0.0), imgui.Cond.FirstUseEver)
        expanded, _ = imgui.Begin("Induction")
        if expanded:
            self._playback_gui(snap)
            imgui.SeparatorText("Device and pull (restart the run)")
            if snap.live:
                self._device_gui(snap)
            else:
                imgui.TextWrapped("A saved run, shown as it was: --set and these controls "
                                  "need a live run (cervixmj view --model ...).")
            _, self.cutaway = imgui.Checkbox("cut away the near half", self.cutaway)
        imgui.End()

    def _playback_gui(self, snap: InductionSnapshot) -> None:
        h = snap.history
        t = snap.shown_s
        dilation = float(np.interp(t, h["time_s"], h["dilation_cm"]))
        effacement = float(np.interp(t, h["time_s"], h["effacement_cm"]))
        p = snap.induction.params
        imgui.TextUnformatted(f"{snap.induction.model} model, {p.device}, {p.tissue_law}")
        imgui.TextUnformatted(f"time {hours_minutes(t)} h:mm   dilation {dilation:.2f} cm   "
                              f"effacement {effacement:.2f} cm")
        imgui.TextWrapped(snap.status)
        if imgui.Button("Pause###play" if snap.playing else "Play###play"):
            self.viewer.send_to_sim(PlayEvent(not snap.playing))
        if snap.live:
            imgui.SameLine()
            if imgui.Button("Restart"):
                self._restart()
        lo, hi = COMPRESSION_H_PER_S
        changed, c = imgui.SliderFloat("h per s", snap.compression_h_per_s, lo, hi, "%.2f",
                                       int(imgui.SliderFlags.Logarithmic))
        imgui.SetItemTooltip("compression: simulated hours\nper second of wall time")
        if changed:
            self.viewer.send_to_sim(CompressionSnapshot(c))
        end_h = float(h["time_s"][-1]) / 3600.0
        shown_h = t / 3600.0 if self._seeking is None else self._seeking
        changed, shown_h = imgui.SliderFloat("time [h]", shown_h, 0.0, max(end_h, 1e-6), "%.2f h")
        imgui.SetItemTooltip("scrub back through the run\n(pauses it)")
        if changed:
            self._seeking = shown_h
            self.viewer.send_to_sim(SeekSnapshot(shown_h * 3600.0))
        if not imgui.IsItemActive():
            self._seeking = None

    def _device_gui(self, snap: InductionSnapshot) -> None:
        for slider in sliders(snap.induction.params):
            value = self.edits[slider.name]
            choices = list(PARAMS[slider.name].bounds.choices)
            if choices:
                changed, k = imgui.Combo(slider.label, choices.index(value), choices)
                if changed:
                    self.edits[slider.name] = choices[k]
                    self._restart()
                continue
            bounds = PARAMS[slider.name].bounds
            lo, hi = max(slider.lo, bounds.lo), min(slider.hi, bounds.hi)
            _, self.edits[slider.name] = imgui.SliderFloat(slider.label, float(value), lo, hi,
                                                           slider.fmt)
            if imgui.IsItemDeactivatedAfterEdit():
                self._restart()
        if snap.refused:
            imgui.TextWrapped(f"not restarted: {snap.refused}")

    def _restart(self) -> None:
        self.viewer.send_to_sim(RestartEvent(tuple(self.edits.items())))

    def _plots_window(self, snap: InductionSnapshot, size: Any) -> None:
        width = min(440.0, 0.36 * size.x)
        imgui.SetNextWindowPos(imgui.Vec2(size.x - width - 10, 10), imgui.Cond.FirstUseEver)
        imgui.SetNextWindowSize(imgui.Vec2(width, size.y - 60), imgui.Cond.FirstUseEver)
        expanded, _ = imgui.Begin("Plots")
        if expanded:
            h = snap.history
            step = max(1, len(h["time_s"]) // PLOT_POINTS)
            x = Axis(h["time_s"][::step] / 3600.0, max(float(h["time_s"][-1]) / 3600.0, 0.1),
                     snap.shown_s / 3600.0,
                     max(80.0, (imgui.GetContentRegionAvail().y - 12.0) / 3.0))
            x.plot("dilation [cm]", [("dilation", h["dilation_cm"][::step])])
            x.plot("dilation rate [cm/h]", [("model", h["dilation_rate_cm_per_h"][::step]),
                                            ("set point", h["desired_rate_cm_per_h"][::step])])
            k2 = h["k2_N_per_m"][::step]
            x.plot("K1 [N m/rad]", [("K1", h["k1_Nm_per_rad"][::step])],
                   ("K2 [N/m]", k2) if np.any(k2) else None)
        imgui.End()


@dataclasses.dataclass(frozen=True)
class Axis:
    """The plots' common time axis [h], the shown time marked on it."""

    t_h: np.ndarray
    end_h: float
    shown_h: float
    height: float

    def plot(self, title: str, lines: list[tuple[str, np.ndarray]],
             right: tuple[str, np.ndarray] | None = None) -> None:
        """One ImPlot plot of ``lines`` (a legend when there are several), ``right`` on
        a second y axis."""
        flags = 0 if len(lines) + (right is not None) > 1 else int(implot.Flags.NoLegend)
        if not implot.BeginPlot(title, imgui.Vec2(-1.0, self.height), flags):
            return
        implot.SetupAxes("time [h]", "", 0, int(implot.AxisFlags.AutoFit))
        implot.SetupAxisLimits(implot.Axis.X1, 0.0, self.end_h, implot.Cond.Always)
        if right is not None:
            implot.SetupAxis(implot.Axis.Y2, right[0], int(implot.AxisFlags.AuxDefault)
                             | int(implot.AxisFlags.AutoFit))
        implot.SetupLegend(implot.Location.SouthEast, int(implot.LegendFlags.Horizontal))
        for label, ys in lines:
            if np.isfinite(ys).any():
                implot.PlotLine(label, self.t_h, ys)
        if right is not None:
            implot.SetAxes(implot.Axis.X1, implot.Axis.Y2)
            implot.PlotLine(right[0], self.t_h, right[1])
        implot.TagX(self.shown_h, imgui.Vec4(1.0, 0.8, 0.3, 1.0), True)
        implot.EndPlot()
