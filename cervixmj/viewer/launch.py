"""Where the live viewer listens and how it starts: the host and port checks, the URL line,
and MuJoCo Studio's web viewer (or, with ``native``, its desktop window) on the plugins.

Studio's WebViewer serves HTTP and WebSockets without authentication; it binds either the
loopback interface or every interface, nothing in between, so those are the two hosts.
"""

from __future__ import annotations

import argparse
import os
import sys

from cervixmj.induction import Induction
from cervixmj.parameter import ParameterError
from cervixmj.trajectory import Trajectory
from cervixmj.viewer.playback import COMPRESSION_H_PER_S

LOOPBACK = ("127.0.0.1", "localhost")
EVERY_INTERFACE = ("0.0.0.0", "::")
TITLE = "cervixmj live viewer"


def command(args: argparse.Namespace) -> None:
    """``cervixmj view``: check everything, then serve until Ctrl-C (Studio ends quietly)."""
    lo, hi = COMPRESSION_H_PER_S
    if not lo <= args.compression <= hi:
        raise ParameterError(f"--compression {args.compression:g}: must be in [{lo:g}, {hi:g}] "
                             "simulated hours per wall second")
    if not args.native:
        check_host(args.host)
    run = None
    if args.run:
        from cervixmj.outputs import load_run_with_motion

        run = load_run_with_motion(args.run, "plays", bool(args.config or args.assign))
        induction = run.induction
    else:
        induction = Induction.of(args.model, args.scenario, args.assign, args.config)
        induction.check_builds()
    serve(induction, compression_h_per_s=args.compression, run=run, host=args.host,
          port=args.port, native=args.native)


def check_host(host: str) -> bool:
    """Whether ``host`` keeps the viewer on this machine (True) or opens it to every
    interface (False); any other address is refused, as Studio cannot bind it alone."""
    if host in LOOPBACK:
        return True
    if host in EVERY_INTERFACE:
        return False
    raise ParameterError(f"--host {host!r}: must be 127.0.0.1 (or localhost: this machine "
                         "only, the default) or 0.0.0.0 (or ::: every interface); Studio's web "
                         "viewer cannot listen on one other address alone")


def pick_port(private: bool, port: int | None) -> int:
    """``port`` if it is free, else (None or 0) the first free port from 8080, found the way
    Studio's own server finds it; refused with the reason otherwise."""
    from mujoco.studio.web import web_server

    if port is not None and not 0 <= port <= 65535:
        raise ParameterError(f"--port {port}: must be in [1, 65535] (0: the first free from 8080)")
    try:
        sock = web_server.bind_public_socket("127.0.0.1" if private else "::", port or 0)
    except (RuntimeError, OSError) as exc:
        raise ParameterError(f"--port {port or '(the first free from 8080)'}: {exc}") from None
    chosen = sock.getsockname()[1]
    sock.close()  # Studio binds it again at once; nothing else is started in between
    return chosen


def warning(port: int) -> str:
    return (f"warning: the viewer listens on every interface, port {port}, without "
            "authentication or encryption: whoever reaches it can control it and read this "
            "host's logs and paths. A browser elsewhere also needs localhost or HTTPS for the "
            f"viewer to start: prefer `ssh -L {port}:localhost:{port} THIS_HOST` and --host "
            "127.0.0.1")


def serve(induction: Induction, *, compression_h_per_s: float, run: Trajectory | None = None,
          host: str = "127.0.0.1", port: int | None = None, native: bool = False) -> None:
    """Start the viewer on ``induction`` (stepped live, or ``run``, the saved run of it)
    and block until it is closed (Ctrl-C).

    Web: prints the URL as the first line on stdout, then Studio's own banner."""
    from cervixmj.viewer.plugins import InductionSim, Panel

    plugins = [Panel(), InductionSim(induction, compression_h_per_s, run)]
    if native:
        _native(plugins)
        return
    from mujoco.studio import launch_web, viewer_protocol

    private = check_host(host)
    chosen = pick_port(private, port)
    print(f"http://{'127.0.0.1' if private else 'localhost'}:{chosen}/", flush=True)
    if not private:
        print(warning(chosen), file=sys.stderr, flush=True)
    config = viewer_protocol.ViewerConfig(title=TITLE, gfx="web", http_port=chosen,
                                          private=private)
    launch_web.run(config, plugins=plugins)


def _native(plugins: list) -> None:
    """Studio's desktop window; a one-line RuntimeError where it cannot open."""
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY")
                                                 or os.environ.get("WAYLAND_DISPLAY")):
        raise RuntimeError("--native: no display (DISPLAY and WAYLAND_DISPLAY unset); use the "
                           "browser viewer (drop --native)")
    try:
        from mujoco.studio import launch_native, native_viewer  # noqa: F401 (checks it loads)
    except ImportError as exc:
        raise RuntimeError(f"--native: MuJoCo Studio's desktop viewer does not load here "
                           f"(Python {sys.version.split()[0]}): {exc}; use the browser viewer "
                           "(drop --native)") from None
    from mujoco.studio import viewer_protocol

    launch_native.run(viewer_protocol.ViewerConfig(title=TITLE), plugins=plugins)
