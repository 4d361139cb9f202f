"""Where the toolkit keeps what it computes once per machine (compiled code)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def cache_dir() -> Path:
    """The toolkit's cache folder: ``$CONSTRAINED_CONTROL_CACHE``, else
    ``$XDG_CACHE_HOME/constrained-control``, else ``~/.cache/constrained-control``.

    Falls back to a folder in the system's temporary directory when that is not writable.
    """
    env = os.environ.get("CONSTRAINED_CONTROL_CACHE")
    if env:
        base = Path(env)
    else:
        xdg = os.environ.get("XDG_CACHE_HOME")
        base = (Path(xdg) if xdg else Path.home() / ".cache") / "constrained-control"
    try:
        base.mkdir(parents=True, exist_ok=True)
        probe = base / f".probe-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
        return base
    except OSError:
        fallback = Path(tempfile.gettempdir()) / f"constrained-control-{os.getuid()}"
        fallback.mkdir(parents=True, exist_ok=True)
        return fallback


def sources_digest() -> str:
    """sha256 of what the compiled code is built from: every package module that defines
    numba functions, and numba's and Python's versions (editing any other module, a CLI or a
    docstring of a plain class, changes nothing compiled and keeps the cache). Computed once
    per process."""
    if not _DIGEST:
        import hashlib
        import sys
        from importlib.metadata import version

        h = hashlib.sha256(f"numba {version('numba')} python {sys.version}".encode())
        package = Path(__file__).resolve().parent
        for path in sorted(package.rglob("*.py")):
            text = path.read_bytes()
            if b"njit" in text:
                h.update(str(path.relative_to(package)).encode())
                h.update(text)
        _DIGEST.append(h.hexdigest())
    return _DIGEST[0]


_DIGEST: list[str] = []


def package_digest() -> str:
    """sha256 of every Python source of the package (what must match for two processes to
    compute the same thing, e.g. a sweep's client and its workers)."""
    import hashlib

    h = hashlib.sha256()
    package = Path(__file__).resolve().parent
    for path in sorted(package.rglob("*.py")):
        h.update(str(path.relative_to(package)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def configure_numba_cache() -> None:
    """Point numba's cache at ``cache_dir()/numba/<digest>`` unless the user chose one.

    Called before any of the package's compiled functions is defined, so that they are cached
    in the user's cache folder rather than in the source tree. The folder is named by a digest
    of the package's sources: numba invalidates a cached function when its own file changes,
    not when a function it calls from another file does, so a folder per source version is
    what keeps stale machine code from ever being loaded. Older folders are removed (the
    six most recently used are kept, so that a few checkouts of different versions on one
    machine do not evict each other's).
    """
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    base = cache_dir() / "numba"
    digest = sources_digest()[:16]
    target = str(base / digest)
    _prune(base, keep=digest)
    os.environ["NUMBA_CACHE_DIR"] = target
    import sys

    config = sys.modules.get("numba.core.config")
    if config is not None:  # numba was imported before us: it read the environment already
        config.CACHE_DIR = target  # type: ignore[attr-defined]


def _prune(base: Path, keep: str, count: int = 6) -> None:
    """Remove all but the ``count`` most recently used digest folders under ``base``."""
    import shutil

    try:
        folders = sorted(
            (p for p in base.iterdir() if p.is_dir() and p.name != keep),
            key=lambda p: p.stat().st_mtime,
            reverse=True,
        )
    except OSError:
        return
    for old in folders[count - 1 :]:
        shutil.rmtree(old, ignore_errors=True)
