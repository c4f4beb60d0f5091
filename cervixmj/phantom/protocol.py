"""The phantom's line protocol: one JSON object per line between a bench and its controller.

The bench (the virtual one of cervixmj/phantom/bench.py, or real hardware) sends measured
joint states; the controller answers each with a motor command. The messages, the reasons
for what crosses the wire and the rules for ending a session are in docs/phantom-bench.md;
the transports are TCP on localhost, a serial port (pyserial) and a raw file descriptor
(the controller's end of a pseudo-terminal).

Every message, sent or received, goes through one schema: the msgspec Structs below. A
line is read with the decoder of the side that sends it (:data:`BENCH`, :data:`CONTROLLER`),
and a message is sent only once its own line reads back through the same decoder. Why
msgspec: it checks types strictly (the integer 1 is the version, not ``true`` or ``1.0``),
refuses unknown fields, NaN and infinities, and decodes in microseconds, inside a 1 kHz
loop. What the schema cannot know, the session checks: the count of motors in the hello,
each command and state against the drives' limits (:class:`DriveLimits`), ``seq`` and
``t_s`` in order.
"""

from __future__ import annotations

import dataclasses
import functools
import operator
import os
import re
import select
import socket
import sys
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from typing import Annotated, Any, Literal, Protocol

import msgspec
import numpy as np

from cervixmj.parameter import one_line

VERSION = 1
TIMEOUT_S = 2.0  # silence after which a side stops (the bench at zero torque) and says why
MAX_LINE_BYTES = 1 << 16  # a state of 8 motors is about 400 bytes, the bench's hello 1.6 kB
MAX_DEPTH = 8  # the deepest message nests 3 levels (the hello, its motors, a motor)
MAX_MOTORS = 64
MAX_TEXT = 1000  # characters of an error's message or a bye's reason
COMMAND_FIELDS = ("tau_ff", "k", "b", "q_ref")  # tau = tau_ff - k (q - q_ref) - b qdot


class ProtocolError(RuntimeError):
    """A message this side cannot accept (malformed, wrong version, out of order, outside
    the drives' limits)."""


class InvalidMessage(RuntimeError):
    """A message this side was about to send breaks the schema (a NaN, a wrong type): a
    failure of this side, never sent."""


class LinkClosed(ConnectionError):
    """The other side went away without a word (end of stream, broken pipe)."""


class PeerError(RuntimeError):
    """The other side sent an ``error`` message: its text is this exception's."""


# --- the schema ---------------------------------------------------------------------------

Finite = Annotated[float, msgspec.Meta(ge=-sys.float_info.max, le=sys.float_info.max)]  # no NaN, no inf
Vector = Annotated[list[Finite], msgspec.Meta(min_length=1, max_length=MAX_MOTORS)]
Limit = Annotated[float, msgspec.Meta(gt=0.0, le=1e6)]  # SI: rad, m, rad/s, m/s, N m, N, ...
Limits = Annotated[list[Limit], msgspec.Meta(min_length=1, max_length=MAX_MOTORS)]
Seq = Annotated[int, msgspec.Meta(ge=0, le=2**53)]  # exact as a double, as any JSON reader holds it
Text = Annotated[str, msgspec.Meta(max_length=MAX_TEXT)]
CommandField = Literal["tau_ff", "k", "b", "q_ref"]


class Message(msgspec.Struct, tag_field="type", forbid_unknown_fields=True, kw_only=True):
    """Every message: the protocol version (the integer 1) and its ``type`` (the tag)."""

    v: Literal[1]


class ControllerHello(Message, tag="hello"):
    role: Literal["controller"]
    command: list[CommandField] | msgspec.UnsetType = msgspec.UNSET  # the fields its commands carry


class Motor(msgspec.Struct, forbid_unknown_fields=True):
    name: Annotated[str, msgspec.Meta(min_length=1, max_length=64)]
    joint: Literal["hinge", "slide"]
    q_unit: Literal["rad", "m"]
    qdot_unit: Literal["rad/s", "m/s"]
    effort_unit: Literal["N m", "N"]


#: the bench's hello fields that hold one value per motor
PER_MOTOR = ("encoder_resolution", "gear", "effort_limit", "position_limit", "speed_limit",
             "stiffness_limit", "damping_limit")


class BenchHello(Message, tag="hello"):
    role: Literal["bench"]
    motors: Annotated[list[Motor], msgspec.Meta(min_length=1, max_length=MAX_MOTORS)]
    control_rate_hz: Annotated[float, msgspec.Meta(gt=0.0, le=1e6)]
    state_every_cycles: Annotated[int, msgspec.Meta(ge=1, le=1_000_000)]
    encoder_counts_per_rev: Annotated[int, msgspec.Meta(ge=1, le=1 << 32)]
    encoder_resolution: Limits
    gear: Limits
    effort_limit: Limits
    position_limit: Limits
    speed_limit: Limits
    stiffness_limit: Limits
    damping_limit: Limits
    timeout_s: Annotated[float, msgspec.Meta(gt=0.0, le=86400.0)]
    command_fields: list[CommandField]

    def __post_init__(self) -> None:
        n = len(self.motors)
        for name in PER_MOTOR:
            if len(getattr(self, name)) != n:
                raise ValueError(f"{name} has {len(getattr(self, name))} values for {n} motors")


class State(Message, tag="state"):
    seq: Seq
    t_s: Annotated[float, msgspec.Meta(ge=0.0, le=sys.float_info.max)]
    q: Vector
    qdot: Vector

    def __post_init__(self) -> None:
        if len(self.q) != len(self.qdot):
            raise ValueError(f"q has {len(self.q)} values, qdot {len(self.qdot)}")


class Command(Message, tag="command"):
    seq: Seq  # the state it answers
    tau_ff: Vector | msgspec.UnsetType = msgspec.UNSET  # absent (not null): zeros
    k: Vector | msgspec.UnsetType = msgspec.UNSET
    b: Vector | msgspec.UnsetType = msgspec.UNSET
    q_ref: Vector | msgspec.UnsetType = msgspec.UNSET


class Error(Message, tag="error"):
    message: Text


class Bye(Message, tag="bye"):
    reason: Text


class _Envelope(msgspec.Struct):
    """Only to phrase a refusal: a message's version and type, whatever else it holds."""

    v: Any = None
    type: Any = None


def kind(msg: Message | type[Message]) -> str:
    """A message's ``type``."""
    return str(msg.__struct_config__.tag)


class Side:
    """What one side sends, and the decoder the other side reads its lines with."""

    def __init__(self, name: str, *types: type[Message]):
        self.name, self.types = name, types
        self.kinds = tuple(kind(t) for t in types)
        self.decoder = msgspec.json.Decoder(functools.reduce(operator.or_, types))  # by "type"


BENCH = Side("bench", BenchHello, State, Error, Bye)
CONTROLLER = Side("controller", ControllerHello, Command, Error, Bye)
_OWN = {t: msgspec.json.Decoder(t) for side in (BENCH, CONTROLLER) for t in side.types}
_STRINGS = re.compile(rb'"(?:[^"\\]|\\.)*"')
_NOT_BRACKETS = bytes(c for c in range(256) if c not in b"[]{}")


def message(cls: type[Message], **fields: Any) -> Message:
    """A message of type ``cls`` with the protocol version."""
    return cls(v=VERSION, **fields)


def encode(msg: Message) -> bytes:
    """One line of UTF-8 JSON, once it reads back through the schema (msgspec writes a NaN
    as null: the read-back refuses it, as the peer would); InvalidMessage if it does not."""
    line = msgspec.json.encode(msg)
    try:
        _OWN[type(msg)].decode(line)
    except msgspec.ValidationError as exc:
        raise InvalidMessage(f"this side's {kind(msg)} message breaks the protocol ({exc})") from None
    return line + b"\n"


def _check_depth(line: bytes) -> None:
    """ProtocolError for a line nested deeper than MAX_DEPTH (before any parser recurses
    into it): brackets outside strings, counted only when there are enough of them to."""
    if line.count(b"[") + line.count(b"{") <= MAX_DEPTH:
        return
    depth = 0
    for c in _STRINGS.sub(b"", line).translate(None, _NOT_BRACKETS):
        depth += 1 if c in b"[{" else -1
        if depth > MAX_DEPTH:
            raise ProtocolError(f"a message nested deeper than {MAX_DEPTH} levels: {line[:40]!r}...")


def decode(line: bytes, sender: Side) -> Message:
    """Parse and check one line from ``sender``: no longer than MAX_LINE_BYTES, nested no
    deeper than MAX_DEPTH, then the schema: a JSON object of this version, one of the
    sender's types, its fields of their types. ProtocolError saying what is wrong."""
    if len(line) > MAX_LINE_BYTES:
        raise ProtocolError(f"a line longer than {MAX_LINE_BYTES} bytes")
    _check_depth(line)
    try:
        return sender.decoder.decode(line)
    except msgspec.ValidationError as exc:
        raise ProtocolError(_refusal(line, sender, exc)) from None
    except msgspec.DecodeError as exc:
        raise ProtocolError(f"not a JSON line ({exc}): {line[:80]!r}") from None


def printable(text: str) -> str:
    """``text`` with what a terminal would act on (control characters) escaped: the peer's
    words, and the field names it made up, go into this side's one line."""
    return "".join(c if c.isprintable() else ascii(c)[1:-1] for c in text)


def _refusal(line: bytes, sender: Side, exc: msgspec.ValidationError) -> str:
    """Why a line that parses is refused, in the protocol's terms."""
    try:
        env = msgspec.json.decode(line, type=_Envelope)
    except msgspec.ValidationError:
        return f"a message must be a JSON object of the protocol ({printable(one_line(exc, 200))})"
    if type(env.v) is not int or env.v != VERSION:
        return (f"protocol version {one_line(repr(env.v), 40)}: this side speaks version {VERSION} "
                "(the integer)")
    if env.type not in sender.kinds:
        return (f"unknown message type {one_line(repr(env.type), 40)}: a {sender.name} sends "
                f"{', '.join(sender.kinds)}")
    return f"{env.type} message: {printable(one_line(exc, 200))}"


@dataclasses.dataclass(frozen=True)
class DriveLimits:
    """What a bench's drives act on and can measure, per motor (cervixmj/phantom/motors.py
    derives them; the bench's hello declares them): a command or a state outside them is
    refused. Positions in rad or m, speeds rad/s or m/s, efforts N m or N, K N m/rad or N/m,
    B N m s/rad or N s/m."""

    names: tuple[str, ...]
    position: np.ndarray  # |q|, |q_ref| at most
    speed: np.ndarray  # |qdot| at most
    effort: np.ndarray  # |tau_ff| at most
    stiffness: np.ndarray  # K in [0, this]
    damping: np.ndarray  # B in [0, this]

    @classmethod
    def of(cls, hello: BenchHello) -> DriveLimits:
        return cls(tuple(m.name for m in hello.motors), np.array(hello.position_limit),
                   np.array(hello.speed_limit), np.array(hello.effort_limit),
                   np.array(hello.stiffness_limit), np.array(hello.damping_limit))

    def hello_fields(self) -> dict[str, list[float]]:
        return {"position_limit": self.position.tolist(), "speed_limit": self.speed.tolist(),
                "effort_limit": self.effort.tolist(), "stiffness_limit": self.stiffness.tolist(),
                "damping_limit": self.damping.tolist()}

    def _within(self, what: str, value: list[float] | msgspec.UnsetType, lo: np.ndarray, hi: np.ndarray
                ) -> np.ndarray:
        if value is msgspec.UNSET:
            return np.zeros(len(self.names))
        v = np.array(value)
        if v.shape != hi.shape:
            raise ProtocolError(f"{what}: {v.size} values for the bench's {hi.size} motors")
        bad = (v < lo) | (v > hi)
        if bad.any():
            i = int(np.argmax(bad))
            raise ProtocolError(f"{what}[{i}] ({self.names[i]}) = {v[i]:.6g}: outside the drive's "
                                f"range [{lo[i]:.6g}, {hi[i]:.6g}]")
        return v

    def command(self, cmd: Command) -> tuple[np.ndarray, ...]:
        """(tau_ff, k, b, q_ref) of a command (an absent field: zeros), or ProtocolError
        naming the first value outside the drives' limits."""
        zero = np.zeros(len(self.names))
        return (self._within("command.tau_ff", cmd.tau_ff, -self.effort, self.effort),
                self._within("command.k", cmd.k, zero, self.stiffness),
                self._within("command.b", cmd.b, zero, self.damping),
                self._within("command.q_ref", cmd.q_ref, -self.position, self.position))

    def state(self, msg: State) -> tuple[np.ndarray, np.ndarray]:
        """(q, qdot) of a state, or ProtocolError naming the first value no drive measures."""
        return (self._within("state.q", msg.q, -self.position, self.position),
                self._within("state.qdot", msg.qdot, -self.speed, self.speed))


class Link(ABC):
    """A byte stream cut into messages. ``receive`` returns the next message of the other
    side, None when nothing came within the timeout, and raises LinkClosed when the stream
    ended, PeerError when the peer reported an error, ProtocolError for a line the schema
    refuses. ``send`` sends a message the schema accepts (InvalidMessage otherwise)."""

    def __init__(self) -> None:
        self._buffer = bytearray()

    @abstractmethod
    def _read(self, timeout_s: float) -> bytes:
        """Some bytes (b"" if none came in time); LinkClosed at the end of the stream."""

    @abstractmethod
    def _write(self, data: bytes) -> None: ...

    @abstractmethod
    def close(self) -> None: ...

    def send(self, msg: Message) -> None:
        line = encode(msg)
        try:
            self._write(line)
        except (BrokenPipeError, ConnectionResetError) as exc:
            raise LinkClosed(f"the other side closed the link ({exc.strerror or exc})") from None
        except OSError as exc:
            raise LinkClosed(f"the link failed ({exc.strerror or exc})") from None

    def receive(self, timeout_s: float, sender: Side) -> Message | None:
        """The next message from ``sender`` (the other side), None if none came in time."""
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
        msg = decode(line, sender)
        if isinstance(msg, Error):
            raise PeerError(printable(one_line(msg.message, MAX_TEXT)))
        return msg

    def say_goodbye(self, last: type[Bye | Error], text: str) -> None:
        """Send a last Bye (reason) or Error (message), one line cut to MAX_TEXT, if the
        link still takes it."""
        text = one_line(text, MAX_TEXT)
        try:
            self.send(message(Bye, reason=text) if last is Bye else message(Error, message=text))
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


def motor_table(names: Sequence[str], kinds: Sequence[str]) -> list[Motor]:
    """The hello's motor list: name, joint type and the units of q, qdot and effort."""
    units = {"hinge": ("rad", "rad/s", "N m"), "slide": ("m", "m/s", "N")}
    return [Motor(n, joint, *units[joint]) for n, joint in zip(names, kinds)]


class Controller(Protocol):
    """What drives a bench: cervixmj/phantom/controller.py's PhantomController and its kin.
    Vectors in the bench's motor order (its hello), SI units per motor."""

    period_s: float  # the controller's period: one state per period

    def impedance(self, measured_q: np.ndarray, measured_qdot: np.ndarray, t: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(K, B, q_ref) per motor for the measured state at time ``t`` [s]."""
        ...


def receive(link: Link, timeout_s: float, what: str, sender: Side) -> Message:
    """The next message from ``sender``, or TimeoutError naming ``what`` did not come."""
    msg = link.receive(timeout_s, sender)
    if msg is None:
        raise TimeoutError(f"no {what} within {timeout_s:g} s")
    return msg


def check_hello(hello: Message, period_s: float, motors: Sequence[str] | None = None) -> DriveLimits:
    """The drives' limits of a bench whose hello suits a controller of period ``period_s``
    driving ``motors`` (in order; None: any), or ProtocolError saying why not."""
    if not isinstance(hello, BenchHello):
        raise ProtocolError(f"expected the bench's hello, got a {kind(hello)} message")
    names = [m.name for m in hello.motors]
    if motors is not None and names != list(motors):
        raise ProtocolError(f"hello.motors: the bench has {one_line(', '.join(names), 200)}; this "
                            f"controller drives {', '.join(motors)}")
    rate_hz = hello.control_rate_hz / hello.state_every_cycles
    if abs(rate_hz * period_s - 1.0) > 1e-9:
        raise ProtocolError(f"the bench sends a state at {rate_hz:g} Hz; this controller runs at "
                            f"{1.0 / period_s:g} Hz")
    return DriveLimits.of(hello)


def check_state(msg: State, last: State | None, limits: DriveLimits) -> tuple[np.ndarray, np.ndarray]:
    """(q, qdot) of a state that follows ``last`` (seq and t_s increase) within the drives'
    limits, or ProtocolError saying why not."""
    if last is not None and not (msg.seq > last.seq and msg.t_s > last.t_s):
        raise ProtocolError(f"state {msg.seq} at t = {msg.t_s:.9g} s after state {last.seq} at "
                            f"t = {last.t_s:.9g} s: seq and t_s must increase")
    return limits.state(msg)


def check_command(cmd: Message, seq: int, limits: DriveLimits) -> tuple[np.ndarray, ...]:
    """(tau_ff, k, b, q_ref) of the answer to state ``seq``, or ProtocolError: another
    message, a command for another state (stale or out of order), or one outside ``limits``."""
    if not isinstance(cmd, Command):
        raise ProtocolError(f"expected a command, got a {kind(cmd)} message")
    if cmd.seq != seq:  # never act on an answer to another state
        raise ProtocolError(f"a command for state {cmd.seq} while state {seq} waits for "
                            "its own: stale or out of order")
    return limits.command(cmd)


def drive(link: Link, controller: Controller, *, timeout_s: float = TIMEOUT_S,
          on_state: Callable[[int, float], None] | None = None,
          motors: Sequence[str] | None = None) -> tuple[str, int]:
    """The controller's side of a session: say hello, then answer every state with the
    controller's impedance (K, B, q_ref), until the bench says bye. Returns (what happened,
    exit code): 0 the bench ended the session; 1 it vanished, fell silent for ``timeout_s``
    or broke the protocol (a bad hello included: the peer misbehaved, the command line was
    right); 130 this side was stopped (Ctrl-C, SIGTERM made KeyboardInterrupt): the bench is
    told and stops driving. A controller that raises tells the bench too. ``motors``: the
    motor names the controller drives, in order, which the bench's hello must list."""
    try:
        link.send(message(ControllerHello, role="controller", command=["k", "b", "q_ref"]))
        hello = receive(link, timeout_s, "hello from the bench", BENCH)
        limits = check_hello(hello, controller.period_s, motors)
        last: State | None = None
        while True:
            msg = receive(link, timeout_s, "state from the bench", BENCH)
            if isinstance(msg, Bye):
                return f"the bench ended the session ({msg.reason})", 0
            if not isinstance(msg, State):
                raise ProtocolError(f"expected a state, got a {kind(msg)} message")
            q, qdot = check_state(msg, last, limits)
            last = msg
            k, b, q_ref = controller.impedance(q, qdot, last.t_s)
            link.send(message(Command, seq=last.seq, k=np.asarray(k).tolist(),
                              b=np.asarray(b).tolist(), q_ref=np.asarray(q_ref).tolist()))
            if on_state is not None:
                on_state(last.seq, last.t_s)
    except KeyboardInterrupt:
        link.say_goodbye(Bye, "controller stopped")
        return "controller stopped (interrupted); the bench was told", 130
    except PeerError as exc:
        return f"the bench reported an error: {exc}", 1
    except LinkClosed as exc:
        return f"lost the bench: {exc}", 1
    except TimeoutError as exc:
        link.say_goodbye(Error, f"controller: {exc}")
        return str(exc), 1
    except ProtocolError as exc:
        link.say_goodbye(Error, f"controller refused a message: {exc}")
        return f"protocol error: {exc}", 1
    except Exception as exc:  # the controller itself failed: the bench must not wait for it
        link.say_goodbye(Error, f"controller failed: {type(exc).__name__}: {one_line(exc, 200)}")
        raise
