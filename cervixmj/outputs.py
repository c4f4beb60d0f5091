"""Files a run leaves behind: trajectory.csv, summary.json, joint_positions.csv, tables;
and :func:`load_run`, which reads a run folder back into the Trajectory that wrote it.

Writes are all-or-nothing: each file goes to a temporary name in the same folder and is
renamed into place (:func:`atomic_path`), so an interrupted or failed run never leaves a
half-written file; a folder (a run, a render's frames) is written whole beside the old one
and swapped in (:func:`atomic_dir`), so it holds the whole new output or the old one.
Temporary names hold the writer's pid: what a killed writer (kill -9) left is removed by
the next write into the same place. Files get the usual permissions (0666 less the umask).

An output folder is cervixmj's when it holds the marker file :data:`MARKER`, which every
output folder gets when cervixmj makes it or first writes into it; only then may a later
run write into it again. The checks ``check_out_dir`` / ``check_run_dir`` /
``check_frames_dir`` / ``check_out_file`` let the CLI refuse an output path before any work.
"""

from __future__ import annotations

import contextlib
import csv
import ctypes
import errno
import importlib.metadata
import io
import json
import math
import os
import re
import shutil
import signal
import sys
import tempfile
import threading
import warnings
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from cervixmj import run_folder, variants
from cervixmj.parameter import ParameterError, one_line
from cervixmj.trajectory import Trajectory

_UMASK = os.umask(0)
os.umask(_UMASK)
FILE_MODE = 0o666 & ~_UMASK  # what open() would give; mkstemp alone gives 0600


#: Temporary names are short, so that any legal output name still has room for them; each
#: holds its writer's pid (``.cervixmj-<pid>-<random>``), so that a later writer can tell
#: what a killed one left from what a live one is writing.
TMP_PREFIX = ".cervixmj-"
_TMP_NAME = re.compile(re.escape(TMP_PREFIX) + r"([0-9]+)-")
#: The suffix of the hidden folder an output is set aside in while its new version takes its
#: place (where the two cannot be exchanged in one step): should the writer be killed
#: between the two renames, the next writer puts it back.
_ASIDE = ".old"
#: The file that makes a folder cervixmj's: every output folder gets it when cervixmj makes
#: it or first writes into it (:func:`claimed`, :func:`atomic_dir`), and only a folder that
#: holds it (or is new or empty) may be written into.
MARKER = ".cervixmj"
#: The files of a run folder (write_run); it may hold recordings (``*.rrd``) too.
RUN_FILES = ("trajectory.csv", "summary.json", "joint_positions.csv", MARKER)
#: The files that show a run folder made before the marker: a previous run.
RUN_SIGNATURE = ("summary.json", "trajectory.csv")
#: The command a marker names: set by cervixmj.cli.main ("python": a library call).
COMMAND = "python"
_SWEPT: set[str] = set()  # the folders this process has cleared of killed writers' leftovers


def tmp_prefix() -> str:
    return f"{TMP_PREFIX}{os.getpid()}-"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):  # another user's process, or no pid: keep its files
        return True
    return True


def sweep_stale(folder: Path, once: bool = False) -> None:
    """Remove from ``folder`` the temporary files and folders of cervixmj writers that are
    gone (killed with -9, which no handler sees); ``once``: only if this process has not
    already (a sweep's chunks are thousands of files in one folder). An output that a
    killed swap had set aside, with nothing in its place since, is put back."""
    key = os.path.realpath(folder)
    if once and key in _SWEPT:
        return
    _SWEPT.add(key)
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return
    for entry in entries:
        found = _TMP_NAME.match(entry.name)
        if found is None or _alive(int(found.group(1))):
            continue
        if entry.is_dir(follow_symlinks=False):
            if entry.name.endswith(_ASIDE):
                for kept in Path(entry.path).iterdir():
                    if not os.path.lexists(folder / kept.name):
                        os.rename(kept, folder / kept.name)
            shutil.rmtree(entry.path, ignore_errors=True)
        else:
            with contextlib.suppress(OSError):
                os.unlink(entry.path)


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """The one way a file is written: the block writes a hidden sibling of ``path`` (same
    suffix: encoders pick the format by it), which is renamed onto ``path`` when the block
    ends and removed if it raises, so ``path`` holds the whole new file or the old one, and
    no temporary file is left behind. The file gets the usual permissions. A write that
    fails names ``path`` (an OSError of a plain write names no file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    sweep_stale(path.parent, once=True)
    suffix = path.suffix if len(path.suffix) <= 16 else ""  # (a long one is no format's)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=tmp_prefix(), suffix=suffix)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, FILE_MODE)
        os.replace(tmp, path)
    except BaseException as exc:
        tmp.unlink(missing_ok=True)
        if isinstance(exc, OSError) and exc.filename is None:
            exc.filename = str(path)
        raise


def atomic_write(path: str | Path, text: str) -> None:
    """``text`` (UTF-8, newlines as given) as the file ``path``, whole (:func:`atomic_path`)."""
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="") as fh:
        fh.write(text)


def _marker_text() -> str:
    try:
        version = importlib.metadata.version("cervixmj")
    except importlib.metadata.PackageNotFoundError:
        version = "unknown"
    return json.dumps({"made_by": f"cervixmj {version}", "command": COMMAND,
                       "means": "cervixmj wrote this folder; a later cervixmj run may replace "
                                "what is in it"}, indent=2) + "\n"


@contextlib.contextmanager
def claimed(path: str | Path) -> Iterator[Path]:
    """The output folder ``path`` for the block that writes into it: made if new and marked
    as cervixmj's (:data:`MARKER`), so that a later run may write there again; what killed
    writers left in it is removed. If the block raises before writing anything there, the
    folder is left as it was (a new one is removed again): bad input writes nothing."""
    out = Path(path)
    made, up = [], out
    while not os.path.lexists(up):
        made.append(up)  # innermost first
        up = up.parent
    out.mkdir(parents=True, exist_ok=True)
    marker = out / MARKER
    added = not marker.is_file()
    if added:
        atomic_write(marker, _marker_text())
    try:
        yield out
    except BaseException:
        if added and os.listdir(out) == [MARKER]:
            marker.unlink()
            for folder in made:
                with contextlib.suppress(OSError):
                    folder.rmdir()
        raise


@contextlib.contextmanager
def atomic_dir(path: str | Path, keep: str | None = None) -> Iterator[Path]:
    """The one way a whole folder is written: the block fills a new hidden sibling of
    ``path`` (marked as cervixmj's), which then takes ``path``'s place in one step, so
    ``path`` holds the whole new folder or the old one; if the block raises, the sibling is
    removed. ``keep``: a pattern of the old folder's files that the new one keeps (hard
    links: nothing is copied, so nothing can be lost on the way). Through a link, the folder
    it points to is replaced and the link kept."""
    out = Path(path).resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    sweep_stale(out.parent)
    new = Path(tempfile.mkdtemp(dir=out.parent, prefix=tmp_prefix()))
    try:
        atomic_write(new / MARKER, _marker_text())
        yield new
        for old in sorted(out.glob(keep)) if keep and out.is_dir() else ():
            if not os.path.lexists(new / old.name):
                _link(old, new / old.name)
        os.chmod(new, 0o777 & ~_UMASK)
    except BaseException:
        shutil.rmtree(new, ignore_errors=True)
        raise
    with _signals_held():  # the swap and the old folder's removal are never left half done
        old = _swap(new, out)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def _link(src: Path, dst: Path) -> None:
    """``dst`` as a second name of the file (or link) ``src``; a copy where the file system
    has no hard links."""
    try:
        os.link(src, dst, follow_symlinks=False)
    except OSError:
        shutil.copy2(src, dst, follow_symlinks=False)


def _swap(new: Path, out: Path) -> Path | None:
    """Put the folder ``new`` in ``out``'s place; returns where the old ``out`` now is (to
    be removed), None if there was none."""
    if not os.path.lexists(out):
        os.rename(new, out)
        return None
    if _exchange(new, out):
        return new
    aside = Path(tempfile.mkdtemp(dir=out.parent, prefix=tmp_prefix(), suffix=_ASIDE))
    os.rename(out, aside / out.name)
    os.rename(new, out)
    return aside


#: renameat2's arguments (linux/fcntl.h, linux/fs.h)
_AT_FDCWD, _RENAME_EXCHANGE = -100, 2


def _exchange(a: Path, b: Path) -> bool:
    """Exchange two paths in one step (Linux's renameat2 with RENAME_EXCHANGE), so that no
    moment has neither; False where the system or the file system cannot (then two renames
    do, and a kill between them is undone by the next writer: :func:`sweep_stale`)."""
    if not sys.platform.startswith("linux"):
        return False
    libc = ctypes.CDLL(None, use_errno=True)
    renameat2 = getattr(libc, "renameat2", None)
    if renameat2 is None:  # a C library older than glibc 2.28
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    code = ctypes.get_errno()
    if code in (errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP, errno.EPERM):
        return False
    raise OSError(code, os.strerror(code), str(b))


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """Ctrl-C and SIGTERM held until the block ends, then acted on. (Python runs its signal
    handlers in the main thread only: elsewhere nothing interrupts the block.)"""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held: list[int] = []
    previous = {s: signal.signal(s, lambda n, _frame: held.append(n))
                for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, signal.SIG_DFL if handler is None else handler)
        if held:
            signal.raise_signal(held[0])


def _writable(path: Path, what: str) -> None:
    """Raise ParameterError unless files can be created at ``path`` (made on demand)."""
    base = path
    while not base.exists() and base != base.parent:
        base = base.parent
    if not base.is_dir():
        raise ParameterError(f"{what} {str(path)!r}: {str(base)!r} is a file, so nothing can be "
                             "written under it")
    try:
        with tempfile.TemporaryFile(dir=base):
            pass
    except OSError as exc:
        raise ParameterError(f"{what} {str(path)!r}: cannot write in {str(base)!r} "
                             f"({exc.strerror or exc})") from None


def _names_fit(out: Path, what: str) -> None:
    longest = max((len(part.encode()) for part in out.parts), default=0)
    if longest > 255:
        raise ParameterError(f"{what} {str(out)[:40]!r}...: a name in it is {longest} bytes long, "
                             "more than the 255 a file system allows")
    if out.is_symlink() and not out.exists():
        raise ParameterError(f"{what} {str(out)!r}: is a link to {os.readlink(out)!r}, which does not exist")


def check_out_dir(path: str | Path, what: str = "--out",
                  legacy: Sequence[str] = RUN_SIGNATURE) -> Path:
    """An output folder: not empty text, not a file, writable; new, empty or cervixmj's (it
    holds the :data:`MARKER`, or every file of ``legacy``: one made before the marker), so
    that nobody else's files are replaced or mixed with the run's."""
    if not str(path).strip():
        raise ParameterError(f"{what} '': name a folder (an empty name would write here)")
    out = Path(path)
    _names_fit(out, what)
    if out.exists() and not out.is_dir():
        raise ParameterError(f"{what} {str(path)!r}: is a file, not a folder")
    if out.is_dir():
        try:
            names = sorted(os.listdir(out))
        except OSError as exc:
            raise ParameterError(f"{what} {str(path)!r}: cannot read it ({exc.strerror or exc})") from None
        ours = MARKER in names or bool(legacy) and all((out / name).is_file() for name in legacy)
        if names and not ours:
            raise ParameterError(f"{what} {str(path)!r}: holds {names[0]!r} and is not a folder "
                                 f"cervixmj made (no {MARKER} file in it); use a new or empty folder")
    _writable(out, what)
    return out


def check_run_dir(path: str | Path, what: str = "--out") -> Path:
    """A run folder: as :func:`check_out_dir`, and new, empty, or holding a previous run
    (replaced whole; a recording kept in it, ``*.rrd``, stays)."""
    out = check_out_dir(path, what)
    if out.is_dir():
        other = sorted(e.name for e in out.iterdir() if e.name not in RUN_FILES
                       and not (e.is_file() and e.suffix == ".rrd"))
        if other:
            raise ParameterError(f"{what} {str(path)!r}: holds {other[0]!r}, which is not part of "
                                 "a run; use a new or empty folder (a previous run is replaced)")
    return out


def check_out_file(path: str | Path, suffixes: Sequence[str], what: str = "--out") -> Path:
    """An output file: one of ``suffixes``, not a folder, in a writable place."""
    if not str(path).strip():
        raise ParameterError(f"{what} '': name a file")
    out = Path(path)
    _names_fit(out, what)
    if out.suffix.lower() not in suffixes:
        raise ParameterError(f"{what} {str(path)!r}: must end in {' or '.join(suffixes)}")
    if out.is_dir():
        raise ParameterError(f"{what} {str(path)!r}: is a folder, not a file")
    _writable(out.parent, what)
    return out


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _cells(column: Any) -> list[str]:
    """A column's cells as CSV text: numbers of an array as floats, exactly (``repr`` reads
    back to the same bits); elsewhere a float exactly, None empty, a bool true/false, anything
    else as its text."""
    if isinstance(column, np.ndarray) and column.dtype.kind in "biuf":
        return [repr(v) for v in column.astype(float).tolist()]
    return ["" if v is None else ("true" if v else "false") if isinstance(v, bool | np.bool_)
            else repr(float(v)) if isinstance(v, float | np.floating) else str(v) for v in column]


def csv_text(columns: Mapping[str, Any], comments: Sequence[str] = ()) -> str:
    """The one CSV writer: ``comments`` as ``#`` lines, a header of the column names, then a
    row per index of the equally long columns (:func:`_cells`); a cell with a comma, quote or
    line break is quoted."""
    out = io.StringIO()
    out.writelines(f"# {line}\n" for line in comments)
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(columns)
    writer.writerows(zip(*(_cells(c) for c in columns.values())))
    return out.getvalue()


def read_csv(path: str | Path) -> dict[str, np.ndarray]:
    """A CSV of numbers by column name; ValueError naming the file if it is not one."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy only warns on an empty file
        try:
            data = np.genfromtxt(path, delimiter=",", names=True)
        except (UserWarning, ValueError) as exc:  # (rows of another length: a ValueError)
            raise ValueError(f"{Path(path).name}: {one_line(exc, 200)}") from None
    if data.dtype.names is None:
        raise ValueError(f"{Path(path).name}: no header")
    return {name: np.atleast_1d(data[name]) for name in data.dtype.names}


def joint_names(spec: mujoco.MjSpec) -> list[str]:
    """A column name, with its unit, for every qpos entry (free joints: position, quaternion),
    in the compiled model's order (its bodies depth first), read from the spec: naming the
    columns needs no compiled model."""
    def joints(body: Any) -> Iterator[Any]:
        yield from body.joints
        for child in body.bodies:
            yield from joints(child)

    names = []
    for joint in joints(spec.worldbody):
        name, kind = joint.name, joint.type
        if kind == mujoco.mjtJoint.mjJNT_FREE:
            names += [f"{name}_{a}_m" for a in "xyz"] + [f"{name}_q{a}" for a in "wxyz"]
        elif kind == mujoco.mjtJoint.mjJNT_BALL:
            names += [f"{name}_q{a}" for a in "wxyz"]
        else:
            names.append(f"{name}_rad" if kind == mujoco.mjtJoint.mjJNT_HINGE else f"{name}_m")
    return names


def write_run(traj: Trajectory, out_dir: str | Path) -> Path:
    """``out_dir/trajectory.csv``, ``out_dir/summary.json`` (with the full parameters) and,
    for engine runs, ``out_dir/joint_positions.csv`` (MuJoCo's qpos on the same grid, to
    render or record the run later without simulating again), replacing a previous run
    whole (:func:`atomic_dir`) but for the recordings (``*.rrd``) kept in it."""
    out = check_run_dir(out_dir).resolve()  # through a link: replace what it points to
    with atomic_dir(out, keep="*.rrd") as new:
        atomic_write(new / "trajectory.csv", csv_text(traj.columns))
        if traj.qpos is not None:
            names = joint_names(variants.get(traj.model).spec(traj.params))
            columns = {"time_s": traj["time_s"], **dict(zip(names, traj.qpos.T))}
            atomic_write(new / "joint_positions.csv", csv_text(columns))
        atomic_write(new / "summary.json", json.dumps(_jsonable(_files_absolute(traj.summary)), indent=2)
                     + "\n")
    return out


def _files_absolute(summary: dict[str, Any]) -> dict[str, Any]:
    """The summary with the files its parameters name (a schedule, a balloon's profile or
    mesh) as absolute paths: a relative one was read against the folder render, record or
    view ran in, and from another folder holding a file of that name it read another shape."""
    from cervixmj.params import PARAMS

    params = summary.get("params")
    if not isinstance(params, dict):
        return summary
    files = {k: str(Path(v).resolve()) for k, v in params.items()
             if k in PARAMS and PARAMS[k].bounds.text and isinstance(v, str) and v}
    return {**summary, "params": {**params, **files}} if files else summary


def load_run_with_motion(folder: str, verb: str, overridden: bool = False) -> Trajectory:
    """A saved run for ``--run`` of a command that shows it moving (render, record, view):
    refused if ``--config``/``--set`` were given too (``overridden``) or if it holds no joint
    positions (a reference run)."""
    if overridden:
        raise ParameterError(f"--run {verb} a saved run as it was: drop --config/--set")
    run = load_run(folder)
    if run.qpos is None:
        raise ParameterError(f"--run {folder!r}: no joint_positions.csv (a reference run?)")
    return run


def load_run(folder: str | Path) -> Trajectory:
    """The Trajectory a run folder holds (``cervixmj simulate --out`` or :func:`write_run`):
    columns, summary, parameters and, where written, the joint positions; refused in one
    line (ParameterError) unless it is a run its model could have written
    (cervixmj/run_folder.py)."""
    folder = Path(folder)
    where = f"--run {str(folder)!r}"
    if not folder.is_dir():
        raise ParameterError(f"{where}: not a folder")
    for name in ("summary.json", "trajectory.csv"):
        if not (folder / name).is_file():
            raise ParameterError(f"{where}: not a run folder ({name} missing)")
    try:
        summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError) as exc:
        raise ParameterError(f"{where}: summary.json is not a run's summary "
                             f"({one_line(exc, 200)})") from None
    induction = run_folder.induction_of(summary, where)
    columns = _read_run_csv(folder / "trajectory.csv", where)
    joint_file = folder / "joint_positions.csv"
    qpos = joints = None
    if joint_file.is_file():
        joints = _read_run_csv(joint_file, where)
        names = joint_names(run_folder.spec_of(induction, where))
        if list(joints) != ["time_s", *names]:
            raise ParameterError(f"{where}: joint_positions.csv does not hold the joints of the "
                                 f"{induction.model} model with its device (time_s, {names[0]}, ...)")
        qpos = np.column_stack([joints[n] for n in names])
    run = Trajectory(columns, summary, induction, qpos=qpos)
    run_folder.check(run, where, joints)
    return run


def _read_run_csv(path: Path, where: str) -> dict[str, np.ndarray]:
    try:
        return read_csv(path)
    except (OSError, ValueError, UnicodeDecodeError, IndexError) as exc:
        raise ParameterError(f"{where}: unreadable run file ({one_line(exc, 200)})") from None


def write_table(rows: Sequence[dict[str, Any]], csv_path: Path, md_path: Path) -> str:
    """A list of same-keyed dicts as CSV and as a Markdown table; returns the Markdown."""
    keys = list(rows[0])

    def fmt(v: Any) -> str:
        if isinstance(v, float):
            return "" if not math.isfinite(v) else f"{v:.4g}"
        return str(v)

    md_lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    md_lines += ["| " + " | ".join(fmt(r[k]) for k in keys) + " |" for r in rows]
    md = "\n".join(md_lines) + "\n"
    atomic_write(csv_path, csv_text({k: [fmt(r[k]) for r in rows] for k in keys}))
    atomic_write(md_path, md)
    return md
