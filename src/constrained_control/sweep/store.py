"""A sweep's results: ``DIR/runs.sqlite``, one row per (run, controller), each committed alone.

The contract (README "Robustness sweeps"):

- table ``runs``: ``run``, ``seed``, ``controller``, ``status`` (PRIMARY KEY (run, controller),
  so a row can never be there twice), ``reason``, every scalar of the run's ``metrics.json``
  (per-joint values as ``<key>_<joint>``), the drawn values as ``param_<name>`` columns and
  ``draw_rejections``; columns are added (``ALTER TABLE``) in the same transaction as the
  first row that has them;
- table ``meta`` (key, value): what the sweep was made with (:data:`META_KEYS`); a folder whose
  ``meta`` differs is refused with one line naming the key (``runs`` may grow: a sweep is
  extended by asking for more runs);
- the database is in WAL mode with ``synchronous = FULL``; only the sweep's client process
  writes, one transaction per finished run, so a kill at any moment (SIGTERM, SIGKILL, power
  loss) leaves every committed run and no half-written one;
- ``DIR/.sweep.lock`` (``fcntl.flock``, released by the kernel when its holder dies) is held for
  the whole sweep: a second sweep into the same folder is refused, naming the holder's pid;
- a ``runs.sqlite`` (or its ``-wal``, ``-shm`` or the lock) that is a symbolic link is refused,
  never written through; a damaged ``meta`` or ``runs`` table (a ``runs`` count or a run number
  that is not a number) is refused with one line naming it.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import sqlite3
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from ..errors import OutputError, OutputLocked, SweepMismatch, echo, os_problem
from ..outputs.rundir import check_out_dir

__all__ = ["DB_NAME", "META_KEYS", "SweepStore"]

DB_NAME = "runs.sqlite"
LOCK_NAME = ".sweep.lock"
#: Version of the database layout (``meta`` key ``format``).
FORMAT = "1"
#: The ``meta`` keys a folder must match, in the order they are checked.
META_KEYS = ("format", "spec_sha256", "urdf_sha256", "seed", "controllers", "duration", "version")
#: Columns every row has, and their SQL types.
BASE_COLUMNS = {"run": "INTEGER", "seed": "INTEGER", "controller": "TEXT", "status": "TEXT"}
#: What the meta keys are called in messages.
_SHOWN = {
    "spec_sha256": "the spec (sha256 of its text)",
    "urdf_sha256": "the URDF (sha256 of its text)",
    "seed": "--seed",
    "controllers": "--controllers",
    "duration": "--duration",
    "version": "constrained-control version",
    "format": "database format",
}


def _quote(name: str) -> str:
    return '"' + name.replace('"', '""') + '"'


def _sql_type(value: Any) -> str:
    if isinstance(value, bool | int):
        return "INTEGER"
    if isinstance(value, float):
        return "REAL"
    if isinstance(value, str):
        return "TEXT"
    return "REAL"  # a metric that is null for this run (chattering_onset_s ...)


class SweepStore:
    """``DIR/runs.sqlite``, opened for one sweep (a context manager).

    Args:
        out: The sweep folder (created if missing).

    Raises:
        OutputError: ``out`` is a file, a link, not writable, not empty without being a sweep
            folder, or its database is not a sweep's.
        OutputLocked: Another sweep is writing into ``out``.
    """

    def __init__(self, out: str | Path) -> None:
        self.path = check_out_dir(out)
        shown = str(self.path)
        db = self.path / DB_NAME
        for name in (DB_NAME, f"{DB_NAME}-wal", f"{DB_NAME}-shm", LOCK_NAME):
            if os.path.islink(self.path / name):
                raise OutputError(
                    shown,
                    f"its {name} is a symbolic link (the sweep would write through it); remove "
                    "the link or give another --out",
                )
        try:
            if self.path.is_dir() and not db.exists():
                extra = [p.name for p in self.path.iterdir() if p.name != LOCK_NAME]
                if extra:
                    raise OutputError(
                        shown,
                        f"is not empty and holds no sweep ({DB_NAME}); give a new or empty --out",
                    )
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(shown, os_problem(exc, shown)) from exc
        self._lock_fd = self._lock()
        existed = db.exists()
        try:
            self.conn = sqlite3.connect(db, isolation_level=None, timeout=10.0)
            tables = {
                r[0] for r in self.conn.execute("SELECT name FROM sqlite_master WHERE type='table'")
            }
            if existed and tables and "meta" not in tables:
                raise sqlite3.DatabaseError("it has tables but no 'meta'")
            self.conn.execute("PRAGMA journal_mode=WAL")
            self.conn.execute("PRAGMA synchronous=FULL")
            self.conn.execute("CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT)")
            cols = ", ".join(f"{_quote(k)} {t} NOT NULL" for k, t in BASE_COLUMNS.items())
            self.conn.execute(
                f"CREATE TABLE IF NOT EXISTS runs ({cols}, PRIMARY KEY (run, controller))"
            )
            self.columns = self._columns()
        except sqlite3.DatabaseError as exc:
            with contextlib.suppress(Exception):
                self.conn.close()
            self._unlock()
            raise OutputError(
                str(db), f"is not a sweep database ({exc}); give another --out"
            ) from exc
        if not set(BASE_COLUMNS) <= set(self.columns):
            self.close()
            raise OutputError(str(db), "is not a sweep database; give another --out")

    # ------------------------------------------------------------------ the folder's lock
    def _lock(self) -> int:
        path = self.path / LOCK_NAME
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC | os.O_NOFOLLOW, 0o644)
        except OSError as exc:
            raise OutputError(str(self.path), os_problem(exc, str(path))) from exc
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            try:
                pid: int | None = int(os.pread(fd, 32, 0).decode().strip() or "0") or None
            except (OSError, ValueError):
                pid = None
            os.close(fd)
            who = f" (pid {pid})" if pid else ""
            raise OutputLocked(
                str(self.path),
                pid,
                f"another sweep{who} is writing into it; wait for it to end or give another --out",
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        return fd

    def _unlock(self) -> None:
        if self._lock_fd >= 0:
            os.close(self._lock_fd)  # releases the flock
            self._lock_fd = -1

    def close(self) -> None:
        """Close the database and release the folder."""
        with contextlib.suppress(sqlite3.Error):
            self.conn.close()
        self._unlock()

    def __enter__(self) -> SweepStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ meta
    def meta(self) -> dict[str, str]:
        """The stored ``meta`` table."""
        return dict(self.conn.execute("SELECT key, value FROM meta").fetchall())

    def check_meta(self, given: Mapping[str, str]) -> None:
        """Refuse a folder made with other settings; record ``given`` in a new one.

        ``runs`` may only grow (it is recorded as the largest asked for).

        Raises:
            SweepMismatch: Naming the first key that differs.
        """
        stored = self.meta()
        for key in META_KEYS:
            if key in given and key in stored and stored[key] != given[key]:
                shown = stored[key] if isinstance(stored[key], str) else repr(stored[key])
                raise SweepMismatch(str(self.path), _SHOWN.get(key, key), shown, given[key])
        if "runs" in stored and not (
            isinstance(stored["runs"], str)
            and stored["runs"].isdigit()
            and stored["runs"].isascii()
        ):
            raise OutputError(
                str(self.path / DB_NAME),
                f"its meta 'runs' holds {echo(stored['runs'])}, not a number of runs: the "
                "database is damaged; give another --out",
            )
        self.conn.execute("BEGIN IMMEDIATE")
        try:
            for key, value in given.items():
                if key == "runs" and "runs" in stored:
                    value = str(max(int(stored["runs"]), int(value)))
                self.conn.execute(
                    "INSERT INTO meta (key, value) VALUES (?, ?) "
                    "ON CONFLICT (key) DO UPDATE SET value = excluded.value",
                    (key, str(value)),
                )
            self.conn.execute("COMMIT")
        except BaseException:
            self.conn.execute("ROLLBACK")
            raise

    # ------------------------------------------------------------------ rows
    def _columns(self) -> list[str]:
        return [r[1] for r in self.conn.execute("PRAGMA table_info(runs)").fetchall()]

    def done(self) -> set[tuple[int, str]]:
        """The (run, controller) pairs stored.

        Raises:
            OutputError: A row whose run is not a whole number or whose controller is not text
                (a damaged database).
        """
        out = set()
        for r, c in self.conn.execute("SELECT run, controller FROM runs"):
            if not (isinstance(r, int) and isinstance(c, str)):
                raise OutputError(
                    str(self.path / DB_NAME),
                    f"holds a row of run {echo(r)}, controller {echo(c)} (not a run number and "
                    "a name): the database is damaged; give another --out",
                )
            out.add((r, c))
        return out

    def insert(self, row: Mapping[str, Any]) -> None:
        """Store one finished run, in its own transaction (new columns added in it).

        Raises:
            sqlite3.IntegrityError: The (run, controller) pair is stored already.
        """
        names = list(row)
        new = [n for n in names if n not in self.columns]
        self.conn.execute("BEGIN IMMEDIATE")
        try:
            for name in new:
                self.conn.execute(
                    f"ALTER TABLE runs ADD COLUMN {_quote(name)} {_sql_type(row[name])}"
                )
            cols = ", ".join(_quote(n) for n in names)
            marks = ", ".join("?" for _ in names)
            self.conn.execute(
                f"INSERT INTO runs ({cols}) VALUES ({marks})", [row[n] for n in names]
            )
            self.conn.execute("COMMIT")
        except BaseException:
            self.conn.execute("ROLLBACK")
            raise
        self.columns.extend(new)

    def rows(
        self, runs: int | None = None, controllers: Iterable[str] | None = None
    ) -> list[dict[str, Any]]:
        """The stored rows (of runs < ``runs`` and of ``controllers`` when given), by run."""
        cur = self.conn.execute("SELECT * FROM runs ORDER BY run, controller")
        names = [d[0] for d in cur.description]
        out = [dict(zip(names, r, strict=True)) for r in cur.fetchall()]
        keep = set(controllers) if controllers is not None else None
        return [
            r
            for r in out
            if (runs is None or r["run"] < runs) and (keep is None or r["controller"] in keep)
        ]


def read_rows(out: str | Path) -> list[dict[str, Any]]:
    """The rows of a sweep folder's ``runs.sqlite``, read-only (while a sweep writes it too)."""
    db = Path(out) / DB_NAME
    if not db.is_file():
        raise OutputError(str(out), f"holds no {DB_NAME}; give a folder written by sweep")
    conn = sqlite3.connect(f"{db.resolve().as_uri()}?mode=ro", uri=True, timeout=10.0)
    try:
        cur = conn.execute("SELECT * FROM runs ORDER BY run, controller")
        names = [d[0] for d in cur.description]
        return [dict(zip(names, r, strict=True)) for r in cur.fetchall()]
    finally:
        conn.close()
