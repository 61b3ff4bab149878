"""Result folders that appear complete or not at all.

Every result file is written into a *staging* folder next to its destination
(``<parent>/.<name>.tmp-<pid>``), each file through a temporary name and ``os.replace``;
then ``manifest.json`` records every file (size and SHA-256) and the staging folder is renamed
onto the destination in one ``rename(2)``. A reader therefore sees the whole result or none of
it, and :func:`verify` detects a folder whose files are not those of its manifest.

- One writer per destination: :func:`prepare` takes an exclusive, non-blocking ``flock`` on
  ``<parent>/.<name>.lock``; a second writer gets :class:`~tvic.errors.ResultLockedError`.
- Nothing overwritten silently: a destination that exists and is not empty is refused unless
  ``overwrite=True``, and then only when it is a tvic result (a folder of somebody else's files
  is never deleted); the old folder is moved aside and removed once the new one is in place, so
  that no file of the old result remains.
- Run folders: :func:`next_run_folder` gives ``<base>/001``, ``002``, ... (the first number
  neither on disk nor locked by a running writer) and :func:`publish` points
  ``<base>/latest`` at the newest.
- The location is checked before a run (:func:`check_location`): a path through a file, a
  folder that is not writable, a NUL byte, a symlink loop, too little free space.
- A write that fails after the run (disk full, folder removed) writes the results again into a
  fresh temporary folder of the system and names it in the error (``OutputError.kept``).
"""
from __future__ import annotations

import errno
import hashlib
import json
import os
import re
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from .errors import OutputError, ResultFileError, ResultLockedError

__all__ = ["atomic_write", "MANIFEST", "is_result", "verify", "check_location", "prepare",
           "publish", "Target", "next_run_folder", "LATEST", "write_manifest", "refresh_manifest", "json_default"]

#: Name of the manifest of a result folder.
MANIFEST = "manifest.json"
#: Name of the pointer to the newest run folder of a base folder.
LATEST = "latest"
#: Files that mark a folder written by older tvic versions (no manifest).
_LEGACY = ("metrics.json", "runs.json")
_RUN = re.compile(r"^\d{3,}$")


def json_default(o):
    """JSON for what results hold besides plain types: arrays as lists, numpy scalars as
    numbers, anything else as its string."""
    import numpy as np

    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    return str(o)


def atomic_write(path, data) -> Path:
    """Write ``data`` (bytes or str, or a callable ``f(fileobj)``) to ``path`` through a
    temporary name in the same folder and ``os.replace``: ``path`` holds the old content or
    the new, never a part."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            if callable(data):
                data(f)
            else:
                f.write(data.encode("utf-8") if isinstance(data, str) else data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        with _suppress():
            os.unlink(tmp)
        raise
    return path


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


class _suppress:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return exc[0] is not None and issubclass(exc[0], OSError)


def _sha256(p: Path) -> str:
    h = hashlib.sha256()
    with open(p, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def write_manifest(folder: Path, info: dict | None = None) -> dict:
    """Record every file under ``folder`` (relative path, bytes, SHA-256) in manifest.json.

    A sub-folder with a manifest of its own (a study inside a reproduction) is listed under
    ``"parts"`` and its files are left to its own manifest.
    """
    folder = Path(folder)
    files, parts = {}, []

    def walk(d: Path):
        for p in sorted(d.iterdir()):
            if p.is_dir() and not p.is_symlink():
                if (p / MANIFEST).is_file():
                    parts.append(p.relative_to(folder).as_posix())
                else:
                    walk(p)
            elif p.is_file() and not (d == folder and p.name == MANIFEST):
                files[p.relative_to(folder).as_posix()] = {"bytes": p.stat().st_size,
                                                           "sha256": _sha256(p)}

    walk(folder)
    doc = {"format": 1, **(info or {}), "files": files}
    if parts:
        doc["parts"] = parts
    atomic_write(folder / MANIFEST, json.dumps(doc, indent=2) + "\n")
    return doc


def refresh_manifest(folder) -> dict:
    """Re-record the files of ``folder`` in its manifest (after ``tvic plot`` redrew its
    figures), keeping the manifest's other entries."""
    folder = Path(folder)
    try:
        info = json.loads((folder / MANIFEST).read_text())
    except (OSError, ValueError):
        info = {}
    info = {k: v for k, v in info.items() if k not in ("files", "format", "parts")}
    return write_manifest(folder, info)


def is_result(folder) -> bool:
    """Whether ``folder`` holds a tvic result (a manifest, or the files of older versions)."""
    folder = Path(folder)
    return (folder / MANIFEST).is_file() or all((folder / f).is_file() for f in _LEGACY)


def verify(folder) -> dict:
    """The manifest of ``folder`` after checking that every file it lists is there with its
    recorded size and checksum; :class:`~tvic.errors.ResultFileError` naming the files that
    are not. A folder without a manifest (older versions) returns ``{}``."""
    folder = Path(folder)
    m = folder / MANIFEST
    if not m.is_file():
        return {}
    try:
        doc = json.loads(m.read_text())
        files = doc["files"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ResultFileError(f"{m}: not a readable manifest ({exc})") from None
    bad = []
    for part in doc.get("parts", []):
        if not (folder / part / MANIFEST).is_file():
            bad.append(f"{part}/ missing")
        else:
            verify(folder / part)
    for rel, rec in files.items():
        p = folder / rel
        if not p.is_file():
            bad.append(f"{rel} missing")
        elif p.stat().st_size != rec.get("bytes") or _sha256(p) != rec.get("sha256"):
            bad.append(f"{rel} changed since it was written")
    if bad:
        raise ResultFileError(f"{folder}: the result is incomplete or corrupt: "
                              + "; ".join(bad))
    return doc


# --- locations --------------------------------------------------------------------------

def _os_message(exc: OSError) -> str:
    if exc.errno == errno.ELOOP:
        return "a symlink loop"
    if exc.errno == errno.ENAMETOOLONG:
        return "a name too long for the file system"
    return exc.strerror or str(exc)


def check_location(folder, key: str = "--out", *, overwrite: bool = False,
                   need_bytes: int = 0, existing_ok: bool = False) -> Path:
    """Check before a run that a result can be written to ``folder``.

    Raises :class:`~tvic.errors.OutputError` (naming ``key``) when the path holds a NUL byte
    or a symlink loop, lies under a file, is a file, is an existing folder that is not empty
    (without ``overwrite``, or with it when the folder is not a tvic result), when the nearest
    existing folder is not writable, or when its file system has less than ``need_bytes``
    free. ``existing_ok`` accepts an existing folder as it is (a base of run folders).
    Returns the absolute path.
    """
    text = os.fspath(folder)
    if "\x00" in text:
        raise OutputError(key, f"expected a path without NUL bytes, got {text!r}")
    folder = Path(os.path.abspath(text))
    try:
        if folder.is_symlink() and not folder.exists():
            os.stat(folder)  # raises ELOOP for a loop, ENOENT for a dangling link
        existing = folder
        while not existing.exists():
            if existing.is_symlink():
                os.stat(existing)
            existing = existing.parent
        if existing != folder and not existing.is_dir():
            raise OutputError(key, f"{str(folder)!r} lies under {str(existing)!r}, which is a "
                              "file, not a folder")
        if existing == folder:
            if not folder.is_dir():
                raise OutputError(key, f"{str(folder)!r} is a file, not a folder")
            if existing_ok:
                pass
            elif any(folder.iterdir()):
                if not overwrite:
                    raise OutputError(key, f"{str(folder)!r} already exists and is not empty; "
                                      "pass --overwrite to replace the result in it, or choose "
                                      "another folder")
                if not is_result(folder):
                    raise OutputError(key, f"{str(folder)!r} is not a tvic result (no "
                                      f"{MANIFEST}); refusing to delete its files even with "
                                      "--overwrite")
            parent = folder if existing_ok else folder.parent
        else:
            parent = existing
        if not os.access(parent, os.W_OK | os.X_OK):
            raise OutputError(key, f"the folder {str(parent)!r} is not writable")
        if need_bytes:
            free = shutil.disk_usage(parent).free
            if free < need_bytes:
                raise OutputError(key, f"{free / 1e6:.1f} MB free on the file system of "
                                  f"{str(parent)!r}, the results need about "
                                  f"{need_bytes / 1e6:.1f} MB")
    except OSError as exc:
        raise OutputError(key, f"cannot use {text!r}: {_os_message(exc)}") from None
    except ValueError as exc:  # e.g. embedded NUL from a bytes path
        raise OutputError(key, f"cannot use {text!r}: {exc}") from None
    return folder


@dataclass
class Target:
    """A destination being written (from :func:`prepare`); holds the lock until
    :meth:`release` (or the end of a ``with`` block)."""

    folder: Path
    key: str = "--out"
    overwrite: bool = False
    latest: Path | None = None
    _fd: int | None = field(default=None, repr=False)
    _lock_path: Path | None = field(default=None, repr=False)

    def release(self):
        if self._fd is not None:
            with _suppress():
                os.unlink(self._lock_path)
            os.close(self._fd)
            self._fd = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()
        return False


def _try_lock(path: Path):
    """An exclusive flock on ``path`` (created), or None when another process holds it."""
    import fcntl

    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            return None
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            os.write(fd, f"{os.getpid()}\n".encode())
            return fd
        os.close(fd)  # the holder removed the file between our open and lock: retry


def prepare(folder, key: str = "--out", *, overwrite: bool = False, need_bytes: int = 0,
            latest: Path | None = None) -> Target:
    """Check ``folder`` (:func:`check_location`), create its parents and lock it.

    Raises :class:`~tvic.errors.ResultLockedError` when another process writes it.
    """
    if "\x00" not in os.fspath(folder):
        with _suppress():
            _remove_stale(Path(os.path.abspath(os.fspath(folder))))
    folder = check_location(folder, key, overwrite=overwrite, need_bytes=need_bytes)
    if folder.is_symlink():  # e.g. results/NAME/latest: the run folder it points at
        folder = folder.resolve()
    try:
        folder.parent.mkdir(parents=True, exist_ok=True)
        lock = folder.parent / f".{folder.name}.lock"
        fd = _try_lock(lock)
    except OSError as exc:
        raise OutputError(key, f"cannot use {str(folder)!r}: {_os_message(exc)}") from None
    if fd is None:
        raise ResultLockedError(key, f"another tvic process is writing {str(folder)!r} (lock "
                                f"{str(lock)!r}); wait for it or choose another folder")
    return Target(folder, key, overwrite, latest, fd, lock)


def next_run_folder(base, key: str = "--out", *, need_bytes: int = 0) -> Target:
    """A locked new run folder ``<base>/NNN`` (the first number after the highest on disk that
    no other writer holds); ``<base>/latest`` will point at it once published."""
    base = check_location(base, key, need_bytes=need_bytes, existing_ok=True)
    if base.is_dir() and is_result(base):
        raise OutputError(key, f"{str(base)!r} holds a result itself; its runs cannot go "
                          "inside it (pass --out with a folder of its own)")
    try:
        base.mkdir(parents=True, exist_ok=True)
        nums = [int(p.name) for p in base.iterdir() if _RUN.match(p.name)]
    except OSError as exc:
        raise OutputError(key, f"cannot use {str(base)!r}: {_os_message(exc)}") from None
    n = max(nums, default=0) + 1
    while True:
        folder = base / f"{n:03d}"
        if not folder.exists():
            try:
                return prepare(folder, key, latest=base / LATEST)
            except ResultLockedError:
                pass
        n += 1


def _write_all(staging: Path, write: Callable[[Path], dict | None]) -> None:
    staging.mkdir(parents=True)
    info = write(staging) or {}
    write_manifest(staging, info)


def publish(target: Target, write: Callable[[Path], dict | None]) -> Path:
    """Write a result into ``target`` atomically: ``write(staging)`` fills a staging folder
    (and may return entries for the manifest), the manifest is written, and the folder is
    renamed into place (replacing the old one with ``target.overwrite``).

    A write that fails with an OSError (disk full, folder gone) writes everything again into
    a temporary folder of the system and raises :class:`~tvic.errors.OutputError` naming it.
    """
    folder = target.folder
    staging = folder.parent / f".{folder.name}.tmp-{os.getpid()}"
    old = folder.parent / f".{folder.name}.old-{os.getpid()}"
    try:
        if staging.exists():
            shutil.rmtree(staging)
        _write_all(staging, write)
        if folder.exists() and (folder.is_symlink() or not folder.is_dir()):
            raise OutputError(target.key, f"{str(folder)!r} appeared as a file during the run")
        if folder.is_dir() and any(folder.iterdir()):
            if not target.overwrite:
                raise OutputError(target.key, f"{str(folder)!r} was filled by something else "
                                  "during the run; pass --overwrite or choose another folder")
            os.rename(folder, old)
        elif folder.is_dir():
            folder.rmdir()
        os.rename(staging, folder)
        if old.exists():
            shutil.rmtree(old, ignore_errors=True)
    except OSError as exc:
        with _suppress():
            shutil.rmtree(staging)
        if old.exists() and not folder.exists():
            with _suppress():
                os.rename(old, folder)  # put the old result back
        kept = _rescue(write)
        where = (f"; the results are kept in {str(kept)!r}" if kept is not None
                 else "; writing them to a temporary folder failed too")
        raise OutputError(target.key, f"writing {str(folder)!r} failed: {_os_message(exc)}"
                          + where, kept=kept) from None
    except BaseException:
        with _suppress():
            shutil.rmtree(staging)
        raise
    if target.latest is not None:
        _point(target.latest, folder.name)
    return folder


def _remove_stale(folder: Path) -> None:
    """Staging and moved-aside folders of ``folder`` left by a process that was killed
    (SIGKILL, power loss; its pid is gone): a staging folder is removed, an old result moved
    aside for an overwrite is put back when the new one never arrived."""
    for p in folder.parent.glob(f".{folder.name}.*-*"):
        kind, _, pid = p.name[len(folder.name) + 2:].partition("-")
        if kind not in ("tmp", "old") or not pid.isdigit() or not p.is_dir():
            continue
        try:
            os.kill(int(pid), 0)
            alive = int(pid) != os.getpid()
        except ProcessLookupError:
            alive = False
        except PermissionError:
            alive = True
        if alive:
            continue
        if kind == "old" and not folder.exists():
            with _suppress():  # killed between the two renames: the old result comes back
                os.rename(p, folder)
                continue
        shutil.rmtree(p, ignore_errors=True)


def _rescue(write) -> Path | None:
    try:
        d = Path(tempfile.mkdtemp(prefix="tvic-results-"))
        shutil.rmtree(d)
        _write_all(d, write)
        return d
    except OSError:
        return None


def _point(link: Path, name: str) -> None:
    """``link`` -> ``name`` (a relative symlink), replaced atomically."""
    tmp = link.parent / f".{link.name}.tmp-{os.getpid()}"
    with _suppress():
        os.unlink(tmp)
    try:
        os.symlink(name, tmp)
        os.replace(tmp, link)
    except OSError:  # no symlinks here: a text file naming the newest run
        with _suppress():
            os.unlink(tmp)
        with _suppress():
            atomic_write(link, name + "\n")
