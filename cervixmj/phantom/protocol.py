"""The phantom's line protocol: one JSON object per line between a bench and its controller.

The bench (the virtual one of cervixmj/phantom/bench.py, or real hardware) sends measured
joint states; the controller answers each with a motor command. The messages, the reasons
for what crosses the wire and the rules for ending a session are in docs/phantom-bench.md;
the transports are TCP on localhost, a serial port (pyserial) and a raw file descriptor
(the controller's end of a pseudo-terminal).
"""

from __future__ import annotations

import json
import math
import os
import select
import socket
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import numpy as np

from cervixmj.parameter import one_line

VERSION = 1
TIMEOUT_S = 2.0  # silence after which a side stops (the bench at zero torque) and says why
MAX_LINE_BYTES = 1 << 16  # a state of 8 motors is about 400 bytes
#: fields every message of a type must carry (besides "v" and "type")
REQUIRED: dict[str, tuple[str, ...]] = {
    "hello": ("role",),
    "state": ("seq", "t_s", "q", "qdot"),
    "command": ("seq",),
    "error": ("message",),
    "bye": ("reason",),
}
COMMAND_FIELDS = ("tau_ff", "k", "b", "q_ref")  # tau = tau_ff - k (q - q_ref) - b qdot


class ProtocolError(RuntimeError):
    """A message this side cannot accept (malformed, wrong version, out of order)."""


class LinkClosed(ConnectionError):
    """The other side went away without a word (end of stream, broken pipe)."""


class PeerError(RuntimeError):
    """The other side sent an ``error`` message: its text is this exception's."""


def message(kind: str, **fields: Any) -> dict[str, Any]:
    """A message of type ``kind`` with the protocol version."""
    return {"v": VERSION, "type": kind, **fields}


def encode(msg: dict[str, Any]) -> bytes:
    """One line of UTF-8 JSON; NaN and infinities are refused (JSON has none)."""
    return json.dumps(msg, separators=(",", ":"), allow_nan=False).encode() + b"\n"


def decode(line: bytes) -> dict[str, Any]:
    """Parse and check one line: a JSON object of this version, a known type and its fields."""
    try:
        msg = json.loads(line)
    except (UnicodeDecodeError, ValueError) as exc:
        raise ProtocolError(f"not a JSON line ({exc}): {line[:80]!r}") from None
    if not isinstance(msg, dict):
        raise ProtocolError(f"a message must be a JSON object, got {type(msg).__name__}")
    if msg.get("v") != VERSION:
        raise ProtocolError(f"protocol version {msg.get('v')!r}: this side speaks version {VERSION}")
    kind = msg.get("type")
    if kind not in REQUIRED:
        raise ProtocolError(f"unknown message type {kind!r}: expected one of {', '.join(REQUIRED)}")
    missing = [f for f in REQUIRED[kind] if f not in msg]
    if missing:
        raise ProtocolError(f"{kind} message without {', '.join(missing)}")
    return msg


def vector(msg: dict[str, Any], field: str, n: int) -> list[float]:
    """Field ``field`` of ``msg`` as n finite floats, or a ProtocolError saying what is wrong."""
    value = msg.get(field)
    if not isinstance(value, list) or len(value) != n:
        raise ProtocolError(f"{msg['type']}.{field}: expected a list of {n} numbers, got {value!r:.80}")
    if not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
               for x in value):
        raise ProtocolError(f"{msg['type']}.{field}: every entry must be a finite number")
    return [float(x) for x in value]


class Link(ABC):
    """A byte stream cut into messages. ``receive`` returns the next message, None when
    nothing came within the timeout, and raises LinkClosed when the stream ended and
    PeerError when the peer reported an error."""

    def __init__(self) -> None:
        self._buffer = bytearray()

    @abstractmethod
    def _read(self, timeout_s: float) -> bytes:
        """Some bytes (b"" if none came in time); LinkClosed at the end of the stream."""

    @abstractmethod
    def _write(self, data: bytes) -> None: ...

    @abstractmethod
    def close(self) -> None: ...

    def send(self, msg: dict[str, Any]) -> None:
        try:
            self._write(encode(msg))
        except (BrokenPipeError, ConnectionResetError) as exc:
            raise LinkClosed(f"the other side closed the link ({exc.strerror or exc})") from None
        except OSError as exc:
            raise LinkClosed(f"the link failed ({exc.strerror or exc})") from None

    def receive(self, timeout_s: float) -> dict[str, Any] | None:
        deadline = time.monotonic() + timeout_s
        while (end := self._buffer.find(b"\n")) < 0:
            if len(self._buffer) > MAX_LINE_BYTES:
                raise ProtocolError(f"a line longer than {MAX_LINE_BYTES} bytes")
            left = deadline - time.monotonic()
            if left <= 0.0:
                return None
            self._buffer += self._read(left)
        line = bytes(self._buffer[:end])
        del self._buffer[: end + 1]
        msg = decode(line)
        if msg["type"] == "error":
            raise PeerError(str(msg["message"]))
        return msg

    def say_goodbye(self, kind: str, text: str) -> None:
        """Send a last ``bye`` (reason) or ``error`` (message) if the link still takes it."""
        try:
            self.send(message(kind, **({"reason": text} if kind == "bye" else {"message": text})))
        except (LinkClosed, OSError):
            pass

    def __enter__(self) -> Link:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class SocketLink(Link):
    """A stream socket: TCP (localhost: the bench listens, the controller connects), or one
    end of ``socket.socketpair()`` (both sides in one process)."""

    def __init__(self, sock: socket.socket):
        super().__init__()
        if sock.family in (socket.AF_INET, socket.AF_INET6):  # (a socket pair is AF_UNIX)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # one small line per cycle
        self.sock = sock

    @classmethod
    def connect(cls, port: int, host: str = "127.0.0.1", timeout_s: float = 10.0) -> SocketLink:
        return cls(socket.create_connection((host, port), timeout=timeout_s))

    def _read(self, timeout_s: float) -> bytes:
        self.sock.settimeout(timeout_s)
        try:
            data = self.sock.recv(65536)
        except TimeoutError:
            return b""
        except (ConnectionResetError, OSError) as exc:
            raise LinkClosed(f"the other side closed the link ({exc.strerror or exc})") from None
        if not data:
            raise LinkClosed("the other side closed the link")
        return data

    def _write(self, data: bytes) -> None:
        self.sock.settimeout(None)
        self.sock.sendall(data)

    def close(self) -> None:
        self.sock.close()


def listen(port: int, host: str = "127.0.0.1") -> socket.socket:
    """A listening socket on ``host``:``port`` (0: a free port, read it from getsockname)."""
    return socket.create_server((host, port))


def accept(server: socket.socket, timeout_s: float) -> SocketLink | None:
    """The first controller to connect within ``timeout_s``, or None."""
    server.settimeout(timeout_s)
    try:
        sock, _ = server.accept()
    except TimeoutError:
        return None
    return SocketLink(sock)


class SerialLink(Link):
    """A serial port through pyserial: a device (/dev/ttyUSB0, a pty's /dev/pts/N) or any
    pyserial URL (``serial.serial_for_url``). Raw 8N1; the baud rate matters only on a real
    UART (docs/phantom-bench.md: how many bytes a 1 kHz loop needs)."""

    POLL_S = 0.01  # pyserial's read timeout, set once: setting it reconfigures the port

    def __init__(self, port: str, baud: int = 2_000_000):
        super().__init__()
        import serial

        try:
            self.port = serial.serial_for_url(port, baudrate=baud, timeout=self.POLL_S, write_timeout=1.0)
        except (serial.SerialException, ValueError) as exc:
            raise LinkClosed(f"cannot open serial port {port!r}: {exc}") from None
        self._error = serial.SerialException

    def _read(self, timeout_s: float) -> bytes:
        """What has come, or what comes within POLL_S (receive() loops to its deadline)."""
        try:
            return self.port.read(max(1, self.port.in_waiting))
        except (self._error, OSError) as exc:
            raise LinkClosed(f"the serial port closed ({exc})") from None

    def _write(self, data: bytes) -> None:
        try:
            self.port.write(data)
        except (self._error, OSError) as exc:
            raise LinkClosed(f"the serial port closed ({exc})") from None

    def close(self) -> None:
        self.port.close()


class FdLink(Link):
    """A raw file descriptor: the controller's end of a pseudo-terminal pair (``os.openpty``;
    the bench opens the other end by name with :class:`SerialLink`). On Linux, reading the
    master end once no process holds the slave end open fails with EIO: the peer is gone."""

    def __init__(self, fd: int):
        super().__init__()
        self.fd = fd

    def _read(self, timeout_s: float) -> bytes:
        ready, _, _ = select.select([self.fd], [], [], timeout_s)
        if not ready:
            return b""
        try:
            data = os.read(self.fd, 65536)
        except OSError as exc:
            raise LinkClosed(f"the other side closed the terminal ({exc.strerror or exc})") from None
        if not data:
            raise LinkClosed("the other side closed the terminal")
        return data

    def _write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            view = view[os.write(self.fd, view):]

    def close(self) -> None:
        try:
            os.close(self.fd)
        except OSError:
            pass


def command_vectors(msg: dict[str, Any], n: int) -> tuple[list[float], ...]:
    """(tau_ff, k, b, q_ref) of a command message; an absent field is zeros."""
    return tuple(vector(msg, f, n) if f in msg else [0.0] * n for f in COMMAND_FIELDS)


def motor_table(names: Sequence[str], kinds: Sequence[str]) -> list[dict[str, str]]:
    """The hello's motor list: name, joint type and the units of q, qdot and effort."""
    units = {"hinge": ("rad", "rad/s", "N m"), "slide": ("m", "m/s", "N")}
    return [{"name": n, "joint": kind, "q_unit": units[kind][0], "qdot_unit": units[kind][1],
             "effort_unit": units[kind][2]} for n, kind in zip(names, kinds)]


class Controller(Protocol):
    """What drives a bench: cervixmj/phantom/controller.py's PhantomController and its kin.
    Vectors in the bench's motor order (its hello), SI units per motor."""

    period_s: float  # the controller's period: one state per period

    def impedance(self, measured_q: np.ndarray, measured_qdot: np.ndarray, t: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(K, B, q_ref) per motor for the measured state at time ``t`` [s]."""
        ...


def receive(link: Link, timeout_s: float, what: str) -> dict[str, Any]:
    """The next message, or TimeoutError naming ``what`` did not come."""
    msg = link.receive(timeout_s)
    if msg is None:
        raise TimeoutError(f"no {what} within {timeout_s:g} s")
    return msg


def drive(link: Link, controller: Controller, *, timeout_s: float = TIMEOUT_S,
          on_state: Callable[[int, float], None] | None = None) -> tuple[str, int]:
    """The controller's side of a session: say hello, then answer every state with the
    controller's impedance (K, B, q_ref), until the bench says bye. Returns (what happened,
    exit code): 0 the bench ended the session; 1 it vanished, fell silent for ``timeout_s``
    or broke the protocol; 130 this side was stopped (Ctrl-C, SIGTERM made KeyboardInterrupt):
    the bench is told and stops driving. A controller that raises tells the bench too."""
    try:
        link.send(message("hello", role="controller", command=["k", "b", "q_ref"]))
        hello = receive(link, timeout_s, "hello from the bench")
        if hello["type"] != "hello" or hello.get("role") != "bench":
            raise ProtocolError(f"expected the bench's hello, got a {hello['type']} message")
        n = len(hello.get("motors", ()))
        rate_hz = float(hello.get("control_rate_hz", 0.0)) / max(int(hello.get("state_every_cycles", 1)), 1)
        if abs(rate_hz * controller.period_s - 1.0) > 1e-9:
            raise ProtocolError(f"the bench sends a state at {rate_hz:g} Hz; this controller runs at "
                                f"{1.0 / controller.period_s:g} Hz")
        while True:
            msg = receive(link, timeout_s, "state from the bench")
            if msg["type"] == "bye":
                return f"the bench ended the session ({msg['reason']})", 0
            if msg["type"] != "state":
                raise ProtocolError(f"expected a state, got a {msg['type']} message")
            q, qdot = np.array(vector(msg, "q", n)), np.array(vector(msg, "qdot", n))
            k, b, q_ref = controller.impedance(q, qdot, float(msg["t_s"]))
            link.send(message("command", seq=msg["seq"], k=np.asarray(k).tolist(),
                              b=np.asarray(b).tolist(), q_ref=np.asarray(q_ref).tolist()))
            if on_state is not None:
                on_state(int(msg["seq"]), float(msg["t_s"]))
    except KeyboardInterrupt:
        link.say_goodbye("bye", "controller stopped")
        return "controller stopped (interrupted); the bench was told", 130
    except PeerError as exc:
        return f"the bench reported an error: {exc}", 1
    except LinkClosed as exc:
        return f"lost the bench: {exc}", 1
    except TimeoutError as exc:
        link.say_goodbye("error", f"controller: {exc}")
        return str(exc), 1
    except ProtocolError as exc:
        link.say_goodbye("error", f"controller refused a message: {exc}")
        return f"protocol error: {exc}", 1
    except Exception as exc:  # the controller itself failed: the bench must not wait for it
        link.say_goodbye("error", f"controller failed: {type(exc).__name__}: {one_line(exc, 200)}")
        raise
