"""The run folder: checked before a run, locked while written, switched over whole, verified.

The contract (README "Simulating"):

- :func:`check_out_dir` refuses, before anything is simulated, a folder that is a file or a
  symbolic link (or lies under one), is not writable, has a name the file system refuses, or
  lacks the space.
- :class:`RunDirectory` holds ``DIR/.lock`` (``fcntl.flock``, released by the kernel when the
  holder dies, so a killed run never blocks the next) for the whole run: a second run into
  the same folder is refused, naming the holder's pid.
- :class:`Staging` builds the new run's files in ``DIR/.staging-<pid>-<random>/``, each
  fsynced, then ``metrics.json`` — with the true status, a manifest of every file (bytes and
  sha256) and, last, ``metrics_sha256``, the sha256 of ``metrics.json`` itself (its text with
  those 64 hex digits as zeros) — and renames the folder to ``DIR/.pending`` (the commit
  point). The switch-over
  (:func:`finish_switch_over`) then removes the old ``metrics.json``, moves the new files in,
  removes the old run's other files, and moves the new ``metrics.json`` in last. Whoever
  takes the lock next (a writer or :func:`load_run`) finishes a switch-over that a kill cut
  short, and removes a killed run's staging folder.

So whenever ``DIR/metrics.json`` exists, every file its manifest lists is in ``DIR`` and
matches it; and at every moment — whatever is killed when — :func:`load_run` reads either
the previous complete run or the new complete run, never a mix. :func:`load_run` refuses
(:class:`~constrained_control.errors.DamagedRun`) any damage: a ``metrics.json`` that does not
match its own sha256, is not a run's record (types, nesting) or lists files that do not match,
and a log whose arrays are not the float arrays of the run's joints and rows.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import io
import json
import os
import re
import shutil
import stat
import tempfile
import time
import zipfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DamagedRun, InvalidArgument, OutputError, OutputLocked

LOCK_NAME = ".lock"
STAGING_PREFIX = ".staging-"
PENDING_NAME = ".pending"
METRICS_NAME = "metrics.json"
LOG_NAME = "log.npz"
#: The version of the folder layout, written into ``metrics.json`` as ``format_version``
#: (2: ``metrics.json`` carries its own sha256, ``metrics_sha256``).
FORMAT_VERSION = 2
#: The key of ``metrics.json``'s own sha256 (its last key).
SELF_DIGEST = "metrics_sha256"
#: The end of a ``metrics.json``: its own sha256, the last key (indent 2).
_SELF_DIGEST_END = re.compile(rb',\n  "metrics_sha256": "([0-9a-f]{64})"\n\}\n\Z')
#: Most bytes of a ``metrics.json`` read back.
_METRICS_MAX_BYTES = 64 * 2**20
#: The names a run writes; only files with these names are ever replaced or removed.
RUN_FILE = re.compile(
    r"(metrics\.json|log\.npz|plant\.urdf|replay\.html|fig\d+_[\w.-]{1,120}\.png"
    r"|fig_task_path\.png)"
)
#: The log arrays every run has.
LOG_KEYS = ("t", "q", "v", "tau", "x2", "x2d", "lam", "lam_d", "phi", "V", "rho", "width", "drift")
#: The width of each log array (a row per tick): ``"nv"`` joints, ``"p"`` position coordinates,
#: ``"m"`` constraint rows, a number, or None for a scalar per tick.
_LOG_WIDTHS: dict[str, str | int | None] = {
    "t": None, "q": "nv", "v": "nv", "tau": "nv", "x2": "p", "x2d": "p", "lam": "m",
    "lam_d": "m", "phi": "m", "V": None, "rho": None, "width": None, "drift": None,
    "p_d": 3, "p_tool": 3, "axis_error": None,
}  # fmt: skip
#: The log's constants (not a row per tick) and their shapes.
_LOG_CONSTANTS: dict[str, str | int] = {
    "limit_lower": "nv", "limit_upper": "nv", "limit_velocity": "nv", "limit_effort": "nv",
    "contact_lost": 3,
}  # fmt: skip
#: The longest path a run adds under its folder: ``/.staging-<pid>-<8>/`` and a file name.
_INNER = 32 + 128
#: How long a writer or a reader waits for a lock held only briefly (by a reader) [s].
_LOCK_PATIENCE = 2.0


def _is_run_file(name: str) -> bool:
    return RUN_FILE.fullmatch(name) is not None


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _pathconf(path: Path, name: str, default: int) -> int:
    try:
        value = os.pathconf(path, name)
    except (OSError, ValueError):
        return default
    return value if value > 0 else default


def _nearest_existing(path: Path) -> Path:
    p = path
    while not os.path.lexists(p) and p != p.parent:
        p = p.parent
    return p


def check_out_dir(path: str | Path, needed_bytes: int = 0) -> Path:
    """Check that ``path`` can take a run, creating nothing; return it absolute.

    Args:
        path: The output folder (it may not exist yet).
        needed_bytes: Disk space the run needs (:attr:`~.budget.RunBudget.disk_bytes`).

    Raises:
        OutputError: The path is a file or a symbolic link, is not writable (or cannot be
            created), has a component longer than the file system's name limit or is too long
            as a whole, or its file system has less than ``needed_bytes`` free.
    """
    text = _path_text(path, "path")
    if not text or "\x00" in text:
        raise OutputError(text, "is not a valid folder name; give another --out")
    p = Path(os.path.abspath(text))
    try:
        encoded = os.fsencode(p)
    except UnicodeError as exc:
        raise OutputError(text, "cannot be encoded as a file name; give another --out") from exc
    anc = _nearest_existing(p)
    name_max = _pathconf(anc, "PC_NAME_MAX", 255)
    path_max = _pathconf(anc, "PC_PATH_MAX", 4096)
    for part in p.parts:
        if len(os.fsencode(part)) > name_max:
            raise OutputError(
                text,
                f"its name {part[:40]!r}... is {len(os.fsencode(part))} bytes; the file system "
                f"allows {name_max} per name: give a shorter --out",
            )
    if len(encoded) + _INNER >= path_max:
        raise OutputError(
            text,
            f"the path is {len(encoded)} bytes; with the run's files inside it would pass the "
            f"file system's limit of {path_max}: give a shorter --out",
        )
    for up in reversed(p.parents):  # a link above DIR would take the run elsewhere too
        if up != up.parent and os.path.islink(up):
            raise OutputError(
                text,
                f"lies under a symbolic link, {_short_path(up)}; give the real path "
                f"{_short_path(Path(os.path.realpath(p)))}, or another --out",
            )
    if os.path.lexists(p):
        st = os.lstat(p)
        if stat.S_ISLNK(st.st_mode):
            raise OutputError(
                text, "is a symbolic link; give the folder it points to, or another --out"
            )
        if not stat.S_ISDIR(st.st_mode):
            raise OutputError(text, "is a file, not a folder; give another --out")
        if not os.access(p, os.W_OK | os.X_OK):
            raise OutputError(text, "is not writable; give another --out or fix its permissions")
    else:
        try:
            st = os.stat(anc)
        except OSError as exc:
            raise OutputError(text, f"cannot be created: {anc} is a broken link") from exc
        if not stat.S_ISDIR(st.st_mode):
            raise OutputError(text, f"cannot be created: {anc} is a file, not a folder")
        if not os.access(anc, os.W_OK | os.X_OK):
            raise OutputError(text, f"cannot be created: {anc} is not writable")
    if needed_bytes > 0:
        free = shutil.disk_usage(anc).free
        if free < needed_bytes:
            raise OutputError(
                text,
                f"the run needs about {needed_bytes / 1e6:.3g} MB and its file system has "
                f"{free / 1e6:.3g} MB free; free some space, shorten the run or give another --out",
            )
    return p


def _path_text(path: Any, argument: str) -> str:
    """``path`` (str or os.PathLike of str) as a str, or InvalidArgument."""
    if isinstance(path, str | os.PathLike):
        text = os.fspath(path)
        if isinstance(text, str):
            return text
    raise InvalidArgument(argument, "a folder path (str or pathlib.Path)", path)


def _short_path(path: Path) -> str:
    text = str(path)
    return text if len(text) <= 200 else f"{text[:60]}…{text[-120:]}"


def _read_pid(fd: int) -> int | None:
    try:
        text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _flock(fd: int, mode: int, patience: float) -> bool:
    """Take a lock, waiting up to ``patience`` s; False when it stays held by another."""
    deadline = time.monotonic() + patience
    while True:
        try:
            fcntl.flock(fd, mode | fcntl.LOCK_NB)
            return True
        except BlockingIOError:
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.05)


def _open_lock(path: Path, flags: int) -> int:
    try:
        return os.open(path / LOCK_NAME, flags | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise OutputError(
                str(path), f"{LOCK_NAME} is a symbolic link; remove it (it is the folder's lock)"
            ) from exc
        raise


class RunDirectory:
    """An output folder this process holds: created, locked, cleaned of a killed run's leftovers.

    Use :meth:`open` (or ``with RunDirectory.open(...) as rd:``); :meth:`stage` starts the
    new run's files; :meth:`close` releases the lock (as does the process's death).

    Attributes:
        path: The folder (absolute).
    """

    def __init__(self, path: Path, lock_fd: int) -> None:
        self.path = path
        self._fd: int | None = lock_fd

    @classmethod
    def open(cls, path: str | Path, needed_bytes: int = 0) -> RunDirectory:
        """Check the folder (:func:`check_out_dir`), create it, and take its lock.

        Under the lock, a switch-over cut short by a kill is finished and a killed run's
        staging folder removed.

        Raises:
            OutputError: See :func:`check_out_dir`; or the folder cannot be created.
            OutputLocked: Another process holds the lock (names its pid).
        """
        text = os.fspath(path)
        p = check_out_dir(path, needed_bytes)
        try:
            os.makedirs(p, exist_ok=True)
            if os.path.islink(p) or not p.is_dir():
                raise OutputError(text, "is not a folder; give another --out")
            fd = _open_lock(p, os.O_RDWR | os.O_CREAT)
        except OutputError:
            raise
        except OSError as exc:
            raise OutputError(text, f"cannot be used ({exc.strerror}); give another --out") from exc
        try:
            if not _flock(fd, fcntl.LOCK_EX, _LOCK_PATIENCE):
                pid = _read_pid(fd)
                if pid is not None and _pid_alive(pid):
                    who = f"another run (pid {pid}) is writing into it"
                else:
                    who = "another process is using it"
                raise OutputLocked(text, pid, f"{who}; wait for it to finish or give another --out")
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
            finish_switch_over(p)
            for entry in os.scandir(p):
                if entry.name.startswith(STAGING_PREFIX):
                    _remove(Path(entry.path))
        except OutputError:
            os.close(fd)
            raise
        except OSError as exc:
            os.close(fd)
            raise OutputError(text, f"cannot be used ({exc}); give another --out") from exc
        return cls(p, fd)

    def stage(self) -> Staging:
        """Start the new run's files (in a private staging folder)."""
        if self._fd is None:
            raise OutputError(str(self.path), "the folder was closed")
        return Staging(self)

    def check_space(self, needed_bytes: int) -> None:
        """Refuse a run that needs more disk space than the folder's file system has free.

        Raises:
            OutputError: Naming both numbers and the fixes.
        """
        free = shutil.disk_usage(self.path).free
        if free < needed_bytes:
            raise OutputError(
                str(self.path),
                f"the run needs about {needed_bytes / 1e6:.3g} MB and its file system has "
                f"{free / 1e6:.3g} MB free; free some space, shorten the run or give another --out",
            )

    def abandon(self) -> None:
        """Remove the folder when it holds nothing but the lock (a folder this process created
        for a run that was then refused), and release the lock."""
        try:
            with contextlib.suppress(OSError):
                if self._fd is not None and [e.name for e in os.scandir(self.path)] == [LOCK_NAME]:
                    os.unlink(self.path / LOCK_NAME)
                    os.rmdir(self.path)
        finally:
            self.close()

    def close(self) -> None:
        """Release the lock."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> RunDirectory:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _remove(path: Path) -> None:
    """Remove a file, link or folder tree (never following a link)."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return
    if stat.S_ISDIR(st.st_mode):
        shutil.rmtree(path)
    else:
        os.unlink(path)


def _sha256_file(path: Path) -> tuple[int, str]:
    """Size and sha256 of a regular file (not followed if a link), after an fsync."""
    fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise OSError(errno.EINVAL, f"{path.name} is not a regular file")
        os.fsync(fd)
        h = hashlib.sha256()
        size = 0
        while chunk := os.read(fd, 1 << 20):
            h.update(chunk)
            size += len(chunk)
        return size, h.hexdigest()
    finally:
        os.close(fd)


class Staging:
    """The new run's files, built in ``DIR/.staging-<pid>-<random>/`` and switched over whole.

    Write each file with :meth:`write`, then :meth:`commit` the metrics (written last, with
    the manifest); :meth:`abort` drops everything (the previous run is untouched).
    """

    def __init__(self, rundir: RunDirectory) -> None:
        self.rundir = rundir
        self.dir = Path(tempfile.mkdtemp(prefix=f"{STAGING_PREFIX}{os.getpid()}-", dir=rundir.path))
        self.files: dict[str, dict[str, Any]] = {}

    def path(self, name: str) -> Path:
        """Where to write the file ``name`` (one of the run's names, :data:`RUN_FILE`)."""
        if not _is_run_file(name) or name == METRICS_NAME:
            raise ValueError(f"{name!r} is not a name a run writes")
        return self.dir / name

    def write(self, name: str, writer: Callable[[Path], Any]) -> Any:
        """Call ``writer(path)`` to write the file ``name``, then fsync and record it.

        Returns:
            What ``writer`` returned. If it raised, the partial file is removed and the
            exception propagates.
        """
        path = self.path(name)
        try:
            out = writer(path)
            size, digest = _sha256_file(path)
        except BaseException:
            with contextlib.suppress(OSError):
                _remove(path)
            raise
        self.files[name] = {"bytes": size, "sha256": digest}
        return out

    def commit(self, metrics: dict[str, Any]) -> dict[str, Any]:
        """Write ``metrics.json`` (with ``format_version`` and the ``files`` manifest) and
        switch the folder over to the new run.

        Returns:
            The metrics as written.
        """
        out = dict(metrics)
        out.pop(SELF_DIGEST, None)
        out["format_version"] = FORMAT_VERSION
        out["files"] = {name: self.files[name] for name in sorted(self.files)}
        out[SELF_DIGEST] = "0" * 64  # last: the sha256 of the text with these zeros
        text = json.dumps(out, indent=2, allow_nan=False) + "\n"
        digest = hashlib.sha256(text.encode("utf-8")).hexdigest()
        cut = text.rindex("0" * 64)
        text = text[:cut] + digest + text[cut + 64 :]
        out[SELF_DIGEST] = digest
        fd = os.open(
            self.dir / METRICS_NAME, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o644
        )
        try:
            data = text.encode("utf-8")
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view) :]
            os.fsync(fd)
        finally:
            os.close(fd)
        _fsync_dir(self.dir)
        os.rename(self.dir, self.rundir.path / PENDING_NAME)  # the commit point
        _fsync_dir(self.rundir.path)
        try:
            finish_switch_over(self.rundir.path)
        except OSError as exc:
            raise OutputError(
                str(self.rundir.path),
                f"the new run is complete in {PENDING_NAME} but could not be moved in ({exc}); "
                "fix the folder, then simulate or load_run finishes the move",
            ) from exc
        return out

    def abort(self) -> None:
        """Drop the staged files (the folder keeps the previous run)."""
        with contextlib.suppress(OSError):
            _remove(self.dir)


def _read_manifest(path: Path) -> dict[str, Any] | None:
    """The metrics at ``path`` if they are a valid run record (regular file, JSON, manifest
    of run file names including the log), else None."""
    found = _read_record(path)
    return None if found is None else found[0]


def _read_record(path: Path) -> tuple[dict[str, Any], bytes] | None:
    """:func:`_read_manifest`'s metrics and the file's bytes, or None."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError:
        return None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            return None
        with os.fdopen(os.dup(fd), "rb") as f:
            data = f.read(_METRICS_MAX_BYTES)
    finally:
        os.close(fd)
    try:
        metrics = json.loads(data, parse_constant=_no_constant)
    except (ValueError, RecursionError):  # not JSON, NaN, or nested past the parser's depth
        return None
    if not isinstance(metrics, dict) or not _valid_manifest(metrics.get("files")):
        return None
    return metrics, data


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not JSON")


def _check_record(path: Path, metrics: dict[str, Any], data: bytes) -> dict[str, Any]:
    """A run's record (``metrics.json`` as read by :func:`_read_record`, and its bytes) after
    checking its own sha256 and the types of what readers use; DamagedRun otherwise."""

    def bad(problem: str) -> DamagedRun:
        return DamagedRun(str(path), f"{METRICS_NAME} {problem}; rerun simulate", METRICS_NAME)

    version = metrics.get("format_version")
    if version != FORMAT_VERSION:
        shown = version if isinstance(version, int) and not isinstance(version, bool) else "?"
        raise bad(
            f"has format_version {shown}, not {FORMAT_VERSION} (written by another version of "
            "constrained-control, or altered)"
        )
    end = _SELF_DIGEST_END.search(data)
    if end is None or metrics.get(SELF_DIGEST) != end.group(1).decode():
        raise bad(f"does not end with its own sha256 ({SELF_DIGEST}): altered or damaged")
    zeroed = data[: end.start(1)] + b"0" * 64 + data[end.end(1) :]
    if hashlib.sha256(zeroed).hexdigest() != end.group(1).decode():
        raise bad(f"does not match its own sha256 ({SELF_DIGEST}): altered or damaged")
    kinds: dict[str, type | tuple[type, ...]] = {
        "status": str,
        "reason": str,
        "warnings": list,
        "run": dict,
    }
    for key, kind in kinds.items():
        if not isinstance(metrics.get(key), kind):
            raise bad(f"has no {key!r} of the right type")
    if not all(isinstance(w, str) for w in metrics["warnings"]):
        raise bad("has warnings that are not text")
    spec = metrics["run"].get("spec")
    if spec is not None and not (isinstance(spec, str) and spec and "\x00" not in spec):
        raise bad("has a run.spec that is not a file path")
    return metrics


def _valid_manifest(files: Any) -> bool:
    if not isinstance(files, dict) or LOG_NAME not in files:
        return False
    for name, entry in files.items():
        if not (isinstance(name, str) and _is_run_file(name) and name != METRICS_NAME):
            return False
        if not (
            isinstance(entry, dict)
            and isinstance(entry.get("bytes"), int)
            and isinstance(entry.get("sha256"), str)
            and re.fullmatch(r"[0-9a-f]{64}", entry["sha256"])
        ):
            return False
    return True


def finish_switch_over(path: str | Path) -> bool:
    """Finish switching ``path`` over to a committed run waiting in ``path/.pending``.

    Idempotent; call it only while holding the folder's lock exclusively. Order: the old
    ``metrics.json`` goes first (so no reader ever sees it beside new files), the new files
    move in, the old run's other files go, the new ``metrics.json`` comes last.

    Returns:
        True when a pending run was moved in.
    """
    p = Path(path)
    pending = p / PENDING_NAME
    try:
        st = os.lstat(pending)
    except FileNotFoundError:
        return False
    if not stat.S_ISDIR(st.st_mode):
        os.unlink(pending)
        _fsync_dir(p)
        return False
    metrics = _read_manifest(pending / METRICS_NAME)
    if metrics is None:  # already moved in (killed before the last rmdir), or not ours
        shutil.rmtree(pending)
        _fsync_dir(p)
        return False
    names = set(metrics["files"])
    with contextlib.suppress(FileNotFoundError):
        os.unlink(p / METRICS_NAME)
    _fsync_dir(p)
    for name in sorted(names):
        if os.path.lexists(pending / name):
            os.replace(pending / name, p / name)
    for entry in os.scandir(p):
        if (
            _is_run_file(entry.name)
            and entry.name not in names
            and entry.name != METRICS_NAME
            and not entry.is_dir(follow_symlinks=False)
        ):
            os.unlink(entry.path)
    _fsync_dir(p)
    os.replace(pending / METRICS_NAME, p / METRICS_NAME)  # the new run is visible
    _fsync_dir(p)
    shutil.rmtree(pending)
    _fsync_dir(p)
    return True


@dataclass(frozen=True)
class RunRecord:
    """A complete run read back from its folder (:func:`load_run`).

    Attributes:
        path: The folder.
        metrics: ``metrics.json`` (with ``status``, ``reason``, ``warnings``, ``files`` ...).
        log: The log arrays by name (``t`` (k,), ``q`` (k, nv) ... as written by simulate).
        meta: The log's metadata (joint and position names, the run's settings).
        files: Every file of the run (the manifest's names and ``metrics.json``) → its path.
    """

    path: Path
    metrics: dict[str, Any]
    log: dict[str, np.ndarray]
    meta: dict[str, Any]
    files: dict[str, Path]

    @property
    def status(self) -> str:
        """The run's status (``ok``, ``interrupted``, ``diverged`` ...)."""
        return str(self.metrics.get("status"))


@contextlib.contextmanager
def _reading(path: Path) -> Iterator[int | None]:
    """Hold the folder's lock shared while reading it; yield the lock's fd (None: no lock)."""
    fd = None
    for flags in (os.O_RDWR, os.O_RDONLY):
        try:
            fd = _open_lock(path, flags)
            break
        except OutputError as exc:
            raise DamagedRun(str(path), f"{LOCK_NAME} is a symbolic link; remove it") from exc
        except FileNotFoundError:
            break
        except OSError:
            continue
    if fd is None:
        yield None
        return
    try:
        if not _flock(fd, fcntl.LOCK_SH, _LOCK_PATIENCE):
            pid = _read_pid(fd)
            who = f" (pid {pid})" if pid is not None else ""
            raise DamagedRun(
                str(path),
                f"a run is still being written into it{who}; wait for it to finish",
                METRICS_NAME,
            )
        yield fd
    finally:
        os.close(fd)


def _open_member(path: Path, name: str, where: Path) -> int:
    try:
        fd = os.open(where, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
    except FileNotFoundError as exc:
        raise DamagedRun(
            str(path), f"{name} is missing (listed in metrics.json); rerun simulate", name
        ) from exc
    except OSError as exc:
        problem = "is a symbolic link" if exc.errno == errno.ELOOP else f"cannot be read ({exc})"
        raise DamagedRun(str(path), f"{name} {problem}; rerun simulate", name) from exc
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise DamagedRun(str(path), f"{name} is not a regular file; rerun simulate", name)
    return fd


def _check_member(path: Path, name: str, where: Path, entry: dict[str, Any], keep: bool) -> bytes:
    """Verify one file against its manifest entry; return its bytes when ``keep``."""
    fd = _open_member(path, name, where)
    try:
        size = os.fstat(fd).st_size
        if size != entry["bytes"]:
            raise DamagedRun(
                str(path),
                f"{name} is {size} bytes but metrics.json lists {entry['bytes']} (truncated or "
                "replaced); rerun simulate",
                name,
            )
        h = hashlib.sha256()
        chunks = []
        with os.fdopen(os.dup(fd), "rb") as f:
            while chunk := f.read(1 << 20):
                h.update(chunk)
                if keep:
                    chunks.append(chunk)
    finally:
        os.close(fd)
    if h.hexdigest() != entry["sha256"]:
        raise DamagedRun(
            str(path),
            f"{name} does not match its sha256 in metrics.json (altered or damaged); rerun "
            "simulate",
            name,
        )
    return b"".join(chunks)


def _load_log(path: Path, data: bytes) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    from .budget import MAX_LOG_BYTES

    def bad(problem: str) -> DamagedRun:
        return DamagedRun(
            str(path), f"{LOG_NAME} does not load ({problem}); rerun simulate", LOG_NAME
        )

    try:
        with zipfile.ZipFile(io.BytesIO(data)) as z:
            total = sum(info.file_size for info in z.infolist())
        if total > 2 * MAX_LOG_BYTES:
            raise bad(f"it would expand to {total / 1e9:.3g} GB")
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            log = {k: z[k] for k in z.files}
    except DamagedRun:
        raise
    except (zipfile.BadZipFile, ValueError, OSError, EOFError, KeyError) as exc:
        raise bad(f"{type(exc).__name__}: {exc}") from exc
    missing = [k for k in LOG_KEYS if k not in log]
    if missing:
        raise bad(f"no arrays {', '.join(missing)}")
    if "meta" not in log:
        raise bad("no meta (the joint and position names)")
    raw = log.pop("meta")
    if raw.dtype.kind != "U" or raw.shape != ():
        raise bad("its meta is not text")
    try:
        meta = json.loads(str(raw), parse_constant=_no_constant)
    except (ValueError, RecursionError) as exc:
        raise bad(f"its meta is not JSON: {type(exc).__name__}") from exc
    if not isinstance(meta, dict):
        raise bad("its meta is not a JSON object")
    sizes: dict[str, int] = {}
    for key, size in (("joint_names", "nv"), ("position_names", "p")):
        names = meta.get(key)
        if not (isinstance(names, list) and all(isinstance(x, str) for x in names)):
            raise bad(f"its meta has no {key} (a list of names)")
        sizes[size] = len(names)
    for key, value in log.items():
        if value.dtype.kind != "f":
            raise bad(f"array {key!r} holds {value.dtype.name}, not floats")
    t = log["t"]
    if t.ndim != 1:
        raise bad("array 't' is not one time per tick")
    if not (np.all(np.isfinite(t)) and np.all(np.diff(t) > 0)):
        raise bad("its times t are not finite and increasing")
    n = t.shape[0]
    if log["lam"].ndim != 2:
        raise bad("array 'lam' is not one row of multipliers per tick")
    sizes["m"] = log["lam"].shape[1]
    for key, width in _LOG_WIDTHS.items():
        if key not in log:
            continue
        cols = None if width is None else sizes[width] if isinstance(width, str) else width
        want: tuple[int, ...] = (n,) if cols is None else (n, cols)
        if log[key].shape != want:
            what = "one value" if cols is None else f"{cols} values"
            raise bad(
                f"array {key!r} has shape {log[key].shape}, not {want} (one row per tick of {what})"
            )
    for key, dim in _LOG_CONSTANTS.items():
        shape = (sizes[dim] if isinstance(dim, str) else dim,)
        if key in log and log[key].shape != shape:
            raise bad(f"array {key!r} has shape {log[key].shape}, not {shape}")
    return log, meta


def load_run(path: str | Path) -> RunRecord:
    """Read a run folder written by ``simulate`` and check that it is complete and intact.

    Every file listed in ``metrics.json``'s manifest must exist as a regular file with the
    listed size and sha256, and the log must load with every array. A switch-over cut short
    by a kill is finished first (when the folder is writable), or read through.

    Raises:
        DamagedRun: One line saying what is missing or corrupt: no folder, no
            ``metrics.json`` (nothing written, or a run killed before its end), a
            ``metrics.json`` that is not JSON, has no manifest, does not match its own sha256
            or is not a run's record (types), a file missing or not matching the manifest, a
            log that does not load or whose arrays are not the run's (dtype, widths, times),
            a run still being written.
        InvalidArgument: ``path`` is not a path (None, a number ...).
    """
    p = Path(_path_text(path, "path"))
    if not p.is_dir():
        what = "does not exist" if not os.path.lexists(p) else "is not a folder"
        raise DamagedRun(str(path), f"{what}; give a folder written by simulate")
    with _reading(p) as fd:
        if fd is not None and os.path.lexists(p / PENDING_NAME) and os.access(p, os.W_OK):
            if _flock(fd, fcntl.LOCK_EX, 0.0):  # no other reader: finish a cut switch-over
                with contextlib.suppress(OSError):
                    finish_switch_over(p)
            # back to shared (a failed conversion drops the lock: take it again)
            if not _flock(fd, fcntl.LOCK_SH, _LOCK_PATIENCE):
                raise DamagedRun(str(p), "a run started writing into it; wait for it to finish")
        base = p
        found = _read_record(p / PENDING_NAME / METRICS_NAME)
        if found is not None:  # a committed run whose switch-over was cut short
            base = p / PENDING_NAME
        else:
            found = _load_metrics(p)
        metrics = _check_record(p, *found)

        def where(name: str) -> Path:
            if base != p and os.path.lexists(base / name):
                return base / name
            return p / name

        files: dict[str, Path] = {METRICS_NAME: base / METRICS_NAME}
        log_bytes = b""
        for name, entry in metrics["files"].items():
            data = _check_member(p, name, where(name), entry, keep=name == LOG_NAME)
            if name == LOG_NAME:
                log_bytes = data
            files[name] = where(name)
    log, meta = _load_log(p, log_bytes)
    return RunRecord(p, metrics, log, meta, files)


def _load_metrics(p: Path) -> tuple[dict[str, Any], bytes]:
    target = p / METRICS_NAME
    if not os.path.lexists(target):
        leftover = any(e.name.startswith(STAGING_PREFIX) for e in os.scandir(p))
        why = (
            "a run was killed while writing it, before it finished"
            if leftover
            else "nothing was written, or a run was killed before it finished"
        )
        raise DamagedRun(str(p), f"no {METRICS_NAME}: not a finished run ({why})", METRICS_NAME)
    found = _read_record(target)
    if found is None:
        if os.path.islink(target):
            problem = f"{METRICS_NAME} is a symbolic link, not a run's record"
        else:
            problem = f"{METRICS_NAME} is not valid JSON with a file manifest (damaged, or not "
            problem += "written by this version)"
        raise DamagedRun(str(p), f"{problem}; rerun simulate", METRICS_NAME)
    return found


__all__ = [
    "FORMAT_VERSION",
    "LOCK_NAME",
    "PENDING_NAME",
    "RUN_FILE",
    "STAGING_PREFIX",
    "RunDirectory",
    "RunRecord",
    "Staging",
    "check_out_dir",
    "finish_switch_over",
    "load_run",
]
