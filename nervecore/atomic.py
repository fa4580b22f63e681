"""Whole-or-nothing, no-clobber file writes (imports nothing else from nervecore).

Every file is written to a temporary sibling first, named ``.nctmp-HOST-PID-TOKEN.NAME`` (it keeps
the target's extension, so format-by-extension writers work on it), then *published*:

- ``force=True``: ``os.replace`` over the target (an existing target keeps its permissions);
- ``force=False``: ``os.link(tmp, target)``, which fails when the target exists - the check
  happens at publish time, so a concurrent run cannot slip in between - then the temporary name
  is unlinked. Where hard links are not supported (some FUSE / SMB / FAT mounts) the target name
  is claimed with ``os.open(O_CREAT | O_EXCL)`` (atomic on every local and NFSv3+ file system)
  and the temporary file renamed over the empty placeholder we own: a concurrent run sees the
  name taken and fails the same way.

New files get the mode ``0o666`` minus the umask, applied by the kernel when the temporary file
is created with ``os.open(..., 0o666)`` - the process umask is never changed (no thread race).
Temporary files of runs that died (kill -9) are removed by the next write beside them: the owner's
PID and host are in the name, and a file is removed only when that host is this one and no such
process is alive. :func:`cleanup_on_sigterm` turns SIGTERM into an exception so every temporary
file of the interrupted write is removed on the way out.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import secrets
import signal
import socket
import sys
from pathlib import Path
from typing import IO, Dict, Iterator, List, Sequence, Set

__all__ = ["atomic_write", "publish", "publish_all", "temp_path", "staged", "Staging", "clean_stale",
           "cleanup_on_sigterm", "check_writable", "default_mode", "TEMP_PREFIX"]

#: Every temporary file starts with this (then ``HOST-PID-TOKEN.`` and the target's name).
TEMP_PREFIX = ".nctmp-"
_TEMP = re.compile(r"^\.nctmp-(?P<host>[A-Za-z0-9_]+)-(?P<pid>\d+)-(?P<token>[0-9a-f]+)\.(?P<name>.+)$")
_LIVE: Set[str] = set()  # temporary files this process is writing now (removed on SIGTERM)


def _host() -> str:
    return re.sub(r"[^A-Za-z0-9_]", "_", socket.gethostname() or "host")[:40] or "host"


def temp_path(path: str | os.PathLike) -> Path:
    """A fresh temporary name beside ``path`` that keeps its extension (not yet created)."""
    path = Path(path)
    return path.with_name(f"{TEMP_PREFIX}{_host()}-{os.getpid()}-{secrets.token_hex(4)}.{path.name}")


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True  # exists (another user's) or cannot tell: keep its files
    return True


def clean_stale(directory: str | os.PathLike) -> List[Path]:
    """Remove the temporary files in ``directory`` whose owner (same host) is no longer running.

    A live run's files, another host's files and anything not named like a temporary file are
    never touched. Returns the paths removed.
    """
    removed: List[Path] = []
    host = _host()
    try:
        entries = list(os.scandir(directory))
    except OSError:
        return removed
    for entry in entries:
        m = _TEMP.match(entry.name)
        if not m or m["host"] != host or _alive(int(m["pid"])):
            continue
        with contextlib.suppress(OSError):
            os.unlink(entry.path)
            removed.append(Path(entry.path))
    return removed


def default_mode(directory: str | os.PathLike = ".") -> int:
    """The mode a new file gets here (``0o666`` minus the umask), without touching the umask:
    read from ``/proc/self/status`` where Linux has it, else from a probe file in ``directory``."""
    with contextlib.suppress(OSError, ValueError, StopIteration):
        with open("/proc/self/status", encoding="ascii") as fh:
            line = next(x for x in fh if x.startswith("Umask:"))
        return 0o666 & ~int(line.split()[1], 8)
    probe = temp_path(Path(directory) / "mode-probe")
    os.close(_create(probe))
    try:
        return os.stat(probe).st_mode & 0o777
    finally:
        _discard(probe)


def _create(tmp: Path) -> int:
    """Create ``tmp`` exclusively with mode 0o666 & ~umask (the kernel applies the umask)."""
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o666)
    _LIVE.add(str(tmp))
    return fd


def _discard(tmp: Path) -> None:
    _LIVE.discard(str(tmp))
    with contextlib.suppress(FileNotFoundError, NotADirectoryError):
        os.unlink(tmp)


def _exists_error(path: Path) -> FileExistsError:
    return FileExistsError(errno.EEXIST, f"{path} exists; pass --force to replace it", str(path))


def publish(tmp: str | os.PathLike, path: str | os.PathLike, force: bool = False) -> Path:
    """Move the finished temporary file ``tmp`` to ``path``.

    ``force`` replaces an existing file (keeping its permissions); without it an existing
    ``path`` raises ``FileExistsError`` and ``tmp`` is left for the caller to discard. A
    directory at ``path`` always raises ``IsADirectoryError``.
    """
    tmp, path = Path(tmp), Path(path)
    if path.is_dir():
        raise IsADirectoryError(errno.EISDIR, f"{path} is a directory, not a file name", str(path))
    if force:
        with contextlib.suppress(OSError):
            os.chmod(tmp, path.stat().st_mode & 0o7777)
        os.replace(tmp, path)
    else:
        try:
            os.link(tmp, path)  # fails if path exists, whoever created it and when
        except FileExistsError:
            raise _exists_error(path) from None
        except OSError as exc:
            if exc.errno not in (errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EXDEV, errno.EMLINK,
                                 errno.ENOSYS, errno.EINVAL):
                raise
            try:  # no hard links here: claim the name exclusively, then rename over our placeholder
                os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
            except FileExistsError:
                raise _exists_error(path) from None
            os.replace(tmp, path)
    _discard(tmp)
    return path


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "w", force: bool = True) -> Iterator[IO]:
    """Open a temporary file beside ``path``; publish it as ``path`` only if the block succeeds.

    An exception (or SIGTERM under :func:`cleanup_on_sigterm`) inside the block removes the
    temporary file and leaves an existing ``path`` untouched. ``force=False`` refuses to replace
    an existing ``path`` (``FileExistsError``, checked at publish time). Missing parent folders
    are created.
    """
    path = Path(path)
    if "w" not in mode:
        raise ValueError(f"atomic_write needs a write mode, got {mode!r}")
    path.parent.mkdir(parents=True, exist_ok=True)
    clean_stale(path.parent)
    tmp = temp_path(path)
    fd = _create(tmp)
    try:
        with os.fdopen(fd, mode, **({} if "b" in mode else {"encoding": "utf-8"})) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        publish(tmp, path, force=force)
    finally:
        _discard(tmp)


@contextlib.contextmanager
def staged(paths: Sequence[str | os.PathLike], force: bool = False) -> Iterator[Dict[Path, Path]]:
    """All-or-nothing outputs: ``{target: temporary path}`` to write into (names keep the
    targets' extensions); when the block succeeds every target is published, else none is.

    Without ``force`` a target that exists at publish time raises ``FileExistsError`` and the
    targets already published by this call are removed again (they are ours: just linked).
    """
    targets = [Path(p) for p in paths]
    tmps = {t: temp_path(t) for t in targets}
    for t in targets:
        t.parent.mkdir(parents=True, exist_ok=True)
        clean_stale(t.parent)
        _LIVE.add(str(tmps[t]))
    try:
        yield tmps
        for t in targets:
            if not tmps[t].is_file():
                raise RuntimeError(f"nothing was written for {t}")
        publish_all(tmps, force=force)
    finally:
        for tmp in tmps.values():
            _discard(tmp)


def publish_all(tmps: Dict[Path, Path], force: bool = False) -> None:
    """Publish every ``{target: finished temporary file}``, all or none: without ``force`` a
    target that exists at publish time raises ``FileExistsError`` and the targets already
    published by this call are removed again (they are ours: just linked)."""
    done: List[Path] = []
    try:
        for t, tmp in tmps.items():
            publish(tmp, t, force=force)
            done.append(t)
    except BaseException:
        if not force:
            for t in done:
                with contextlib.suppress(OSError):
                    os.unlink(t)
        raise


class Staging:
    """All-or-nothing outputs whose names come as the work goes (``with Staging(force) as s``):
    :meth:`reserve` gives the temporary path to write a target into, :meth:`drop` gives one up;
    when the block succeeds every reserved target is published (:func:`publish_all`), else none
    is, and folders this staging created are removed again if they stay empty."""

    def __init__(self, force: bool = False) -> None:
        self.force = force
        self.tmps: Dict[Path, Path] = {}
        self._made: List[Path] = []

    def reserve(self, target: str | os.PathLike) -> Path:
        target = Path(target)
        if target in self.tmps:
            raise ValueError(f"{target} is staged twice")
        if not target.parent.is_dir():
            missing = [p for p in [target.parent, *target.parent.parents] if not p.exists()]
            target.parent.mkdir(parents=True, exist_ok=True)
            self._made.extend(missing)
        if all(t.parent != target.parent for t in self.tmps):
            clean_stale(target.parent)
        tmp = temp_path(target)
        _LIVE.add(str(tmp))
        self.tmps[target] = tmp
        return tmp

    def drop(self, target: str | os.PathLike) -> None:
        tmp = self.tmps.pop(Path(target), None)
        if tmp is not None:
            _discard(tmp)

    def __enter__(self) -> "Staging":
        return self

    def __exit__(self, kind, exc, tb) -> None:
        try:
            if kind is None:
                for t, tmp in self.tmps.items():
                    if not tmp.is_file():
                        raise RuntimeError(f"nothing was written for {t}")
                published = False
                try:
                    publish_all(self.tmps, force=self.force)
                    published = True
                finally:
                    if not published:
                        self._remove_made()
            else:
                self._remove_made()
        finally:
            for tmp in self.tmps.values():
                _discard(tmp)

    def _remove_made(self) -> None:
        for tmp in self.tmps.values():
            _discard(tmp)
        for d in sorted(set(self._made), key=lambda p: len(p.parts), reverse=True):  # deepest first
            with contextlib.suppress(OSError):
                d.rmdir()


def check_writable(path: str | os.PathLike, force: bool = False) -> None:
    """Fail early (before any work) when ``path`` cannot be written: ``IsADirectoryError`` for a
    directory, ``FileExistsError`` for an existing file without ``force``, ``NotADirectoryError`` /
    ``PermissionError`` / ``OSError`` naming the folder when no file can be created there. Probes
    the nearest existing folder with a real temporary file (removed at once); creates nothing else."""
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(errno.EISDIR, f"{path} is a directory, not a file name", str(path))
    if path.exists() and not force:
        raise _exists_error(path)
    folder = path.parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    if not folder.is_dir():
        raise NotADirectoryError(errno.ENOTDIR, f"cannot write {path}: {folder} is not a folder", str(folder))
    tmp = temp_path(folder / path.name)
    try:
        os.close(_create(tmp))
    except OSError as exc:
        raise type(exc)(exc.errno, f"cannot write {path}: {exc.strerror or exc} in {folder}", str(folder)) from None
    finally:
        _discard(tmp)


class _Terminated(SystemExit):
    """SIGTERM, as an exception: unwinds (and cleans up) like Ctrl-C."""


@contextlib.contextmanager
def cleanup_on_sigterm() -> Iterator[None]:
    """While active (main thread only), SIGTERM raises ``SystemExit(143)`` so ``finally`` blocks
    run and temporary files are removed; the previous handler is restored afterwards."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):  # pragma: no cover - exercised in a subprocess
        for tmp in list(_LIVE):
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        raise _Terminated(128 + signum)

    try:
        previous = signal.signal(signal.SIGTERM, handler)
    except (ValueError, OSError):  # pragma: no cover
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
        sys.stderr.flush()
