"""Output folders that never lose a user's files.

Rules (each tested in ``tests/test_folders.py`` with real files, processes and signals):

- A run never writes into, empties or replaces the current directory, one of its
  parents, ``$HOME`` or ``/``; ``--out`` must name a folder of its own.
- Every folder twinrotor writes holds a manifest, ``.twinrotor-manifest.json``, listing the
  files it wrote. ``--overwrite`` replaces a folder only if everything in it is listed
  there; a folder holding anything else is refused, and nothing in it is touched.
- A run is staged in a hidden sibling folder ``.twinrotor-tmp-NAME-XXXXXXXX/`` (same
  file system, so the final :func:`os.rename` is atomic) and moved into place at the end.
  If the target appeared or changed during the run (another run writing there), the move
  is refused (exit code 2) and this run's files are kept under a free sibling name.
- Default folder names (``twinrotor-out/COMMAND-YYYYmmdd-HHMMSS``) get ``-2``, ``-3``, ...
  when taken, at the moment of the move, so two runs started in the same second both keep
  their files.
- Staging folders carry a marker (``.twinrotor-staging``: pid, host, start time). A
  staging folder left by a killed run is removed by a later run into the same parent
  folder once its process is gone and the grace period (:data:`STALE_AFTER_S`, 1 hour) has
  passed; nothing without the marker is ever removed.
- Folders get the mode the umask gives (``mkdir``'s), and ``--overwrite`` keeps the mode of
  the folder it replaces.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import shutil
import socket
import stat
import tempfile
import time
import uuid
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

__all__ = [
    "MANIFEST",
    "STALE_AFTER_S",
    "FolderError",
    "FolderLock",
    "Staging",
    "atomic_folder",
    "check_out_folder",
    "clean_stale",
    "read_manifest",
    "reserve_default",
    "write_manifest",
]

MANIFEST = ".twinrotor-manifest.json"
MARKER = ".twinrotor-staging"
LOCK = ".twinrotor-lock"
STAGING_PREFIX = ".twinrotor-tmp-"
STALE_AFTER_S = 3600.0


class FolderError(FileExistsError):
    """An output folder twinrotor must not write (a user error: exit code 2)."""


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _protected(path: Path) -> str | None:
    """Why ``path`` may never be an output folder (None: it may)."""
    cwd = Path.cwd().resolve()
    if path == cwd:
        return "it is the current directory"
    if path in cwd.parents:
        return "it is a parent of the current directory"
    home = os.environ.get("HOME")
    if home and path == Path(home).resolve():
        return "it is your home directory"
    if path == Path(path.anchor):
        return "it is the root of the file system"
    return None


def read_manifest(folder: Path) -> dict | None:
    """The manifest of a folder twinrotor wrote, or None."""
    try:
        data = json.loads((Path(folder) / MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("tool") != "twinrotor":
        return None
    if not isinstance(data.get("files"), list):
        return None
    return data


def _listing(folder: Path) -> list[str]:
    """Every file and folder below ``folder``, relative, folders with a trailing '/'."""
    out = []
    for root, dirs, files in os.walk(folder):
        rel = Path(root).relative_to(folder)
        out += [f"{(rel / d).as_posix()}/" for d in dirs]
        out += [(rel / f).as_posix() for f in files]
    return sorted(out)


def write_manifest(folder: Path, command: str, *, complete: bool = True,
                   run_id: str | None = None, files: list[str] | None = None,
                   extra: dict | None = None) -> dict:
    """Write ``folder``'s manifest atomically: ``files`` (relative paths, folders with a
    trailing '/'), by default everything it holds (a staging folder holds only ours)."""
    from twinrotor import __version__

    folder = Path(folder)
    if files is None:
        files = [f for f in _listing(folder) if f not in (MANIFEST, LOCK)]
    data = {"tool": "twinrotor", "version": __version__, "command": command,
            "run_id": run_id or uuid.uuid4().hex, "complete": complete,
            "written": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "files": files,
            **(extra or {})}  # fmt: skip
    tmp = folder / f".tmp-{MANIFEST}"
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    os.replace(tmp, folder / MANIFEST)
    return data


def _foreign(folder: Path, manifest: dict | None) -> list[str]:
    """Entries of ``folder`` that its manifest does not list (all of them without one).

    Half-written ``.tmp-*`` files of a killed run neither count nor are ever removed.
    """
    own = set(manifest["files"]) | {MANIFEST, LOCK} if manifest else set()
    return [f for f in _listing(folder)
            if f not in own and not (manifest and Path(f).name.startswith(".tmp-"))]


def check_out_folder(out: Path, *, overwrite: bool = False, resume: bool = False) -> dict | None:
    """Refuse an output folder this run must not write; returns its manifest (if any).

    Called before any work. An absent or empty folder is fine; an existing one needs
    ``overwrite`` (or ``resume``) and must hold only twinrotor's files.
    """
    if str(out) == "":
        raise FolderError("--out is empty: name an output folder")
    out = Path(out)
    resolved = out.resolve()
    why = _protected(resolved)
    if why:
        raise FolderError(f"refusing output folder {str(out)!r}: {why}; "
                          "give --out a folder of its own")
    if out.exists() and not out.is_dir():
        raise FolderError(f"output folder {str(out)!r} exists and is not a folder")
    for parent in out.parents:
        if parent.exists() and not parent.is_dir():
            raise FolderError(f"cannot create output folder {str(out)!r}: "
                              f"{str(parent)!r} is a file")
    if not out.exists() or not [p for p in out.iterdir() if p.name != LOCK]:
        return None
    manifest = read_manifest(out)
    if not (overwrite or resume):
        raise FolderError(f"output folder {str(out)!r} exists and is not empty "
                          "(use --overwrite to replace it)")
    foreign = _foreign(out, manifest)
    if foreign:
        raise FolderError(
            f"output folder {str(out)!r} holds files twinrotor did not write "
            f"({', '.join(foreign[:3])}{', ...' if len(foreign) > 3 else ''}); "
            "nothing was replaced: choose another --out")
    return manifest


def remove_own(folder: Path, manifest: dict) -> None:
    """Delete the files ``manifest`` lists in ``folder``, then its folders left empty."""
    folder = Path(folder)
    for rel in [*manifest["files"], MANIFEST, LOCK]:
        if not rel.endswith("/"):
            (folder / rel).unlink(missing_ok=True)
    for rel in sorted((f for f in manifest["files"] if f.endswith("/")),
                      key=lambda f: -f.count("/")):
        with contextlib.suppress(OSError):  # not empty: it holds something not ours
            (folder / rel).rmdir()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def clean_stale(parent: Path, *, grace: float = STALE_AFTER_S) -> list[Path]:
    """Remove staging folders in ``parent`` left by killed twinrotor runs.

    Only folders named ``.twinrotor-tmp-*`` that hold the marker, whose marker is older
    than ``grace`` seconds and whose process (same host) is gone. Returns them.
    """
    removed = []
    try:
        candidates = [p for p in Path(parent).iterdir() if p.name.startswith(STAGING_PREFIX)]
    except OSError:
        return removed
    host = socket.gethostname()
    for path in candidates:
        marker = path / MARKER
        try:
            age = time.time() - marker.stat().st_mtime
            info = json.loads(marker.read_text())
        except (OSError, ValueError):
            continue
        if not isinstance(info, dict) or age < grace:
            continue
        if info.get("host") == host and _alive(int(info.get("pid", -1))):
            continue
        shutil.rmtree(path, ignore_errors=True)
        removed.append(path)
    return removed


def reserve_default(command: str, root: Path = Path("twinrotor-out")) -> Path:
    """Create (empty, exclusively) and return a fresh ``root/COMMAND-TIME[-N]`` folder."""
    base = Path(root) / f"{command}-{time.strftime('%Y%m%d-%H%M%S')}"
    base.parent.mkdir(parents=True, exist_ok=True)
    candidate, n = base, 1
    while True:
        try:
            candidate.mkdir()
            return candidate
        except FileExistsError:
            n += 1
            candidate = base.with_name(f"{base.name}-{n}")


@dataclass
class Staging:
    """Where a run writes (``tmp``) and where its files end up (``out``, final after the
    ``with`` block: a default name may get a ``-N`` suffix)."""

    tmp: Path
    out: Path
    command: str
    run_id: str = field(default_factory=lambda: uuid.uuid4().hex)


def _state(out: Path) -> tuple[str, str | None]:
    """What ``out`` is now: ('absent'|'empty'|'own'|'other', run id)."""
    if not out.exists():
        return "absent", None
    if out.is_dir() and not any(out.iterdir()):
        return "empty", None
    manifest = read_manifest(out) if out.is_dir() else None
    if manifest is None:
        return "other", None
    return "own", manifest.get("run_id")


def _free_name(out: Path) -> Path:
    n = 2
    while True:
        candidate = out.with_name(f"{out.name}-{n}")
        if not candidate.exists():
            return candidate
        n += 1


def _rename_noreplace(src: Path, dst: Path) -> bool:
    """Rename a folder onto ``dst`` if ``dst`` is absent or empty; False if it is taken."""
    try:
        os.rename(src, dst)
    except OSError as exc:
        if exc.errno in (errno.ENOTEMPTY, errno.EEXIST, errno.ENOTDIR, errno.EISDIR):
            return False
        raise
    return True


@contextmanager
def atomic_folder(out: Path | None, *, command: str = "run", overwrite: bool = False,
                  default_root: Path = Path("twinrotor-out")) -> Iterator[Staging]:
    """Stage a run's folder; it becomes ``out`` if the block finishes without error.

    ``out=None`` takes the default name ``default_root/COMMAND-TIME`` (made unique at the
    move). See the module docstring for the rules.
    """
    default = out is None
    if default:
        out = Path(default_root) / f"{command}-{time.strftime('%Y%m%d-%H%M%S')}"
    out = Path(out)
    manifest = None if default else check_out_folder(out, overwrite=overwrite)
    before = ("absent", None) if default else _state(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    clean_stale(out.parent)
    tmp = Path(tempfile.mkdtemp(prefix=f"{STAGING_PREFIX}{out.name}-", dir=out.parent))
    staging = Staging(tmp, out, command)
    try:
        mode = 0o777 & ~_umask()
        if before[0] in ("empty", "own"):
            mode = stat.S_IMODE(out.stat().st_mode)
        os.chmod(tmp, mode)
        (tmp / MARKER).write_text(json.dumps({"pid": os.getpid(), "host": socket.gethostname(),
                                              "started": time.time()}))
        yield staging
        (tmp / MARKER).unlink()
        write_manifest(tmp, command, run_id=staging.run_id)
        staging.out = _move_into_place(tmp, out, before, manifest, default)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _move_into_place(tmp: Path, out: Path, before: tuple[str, str | None],
                     manifest: dict | None, default: bool) -> Path:
    now = _state(out)
    if default:
        target = out
        while not (now[0] in ("absent", "empty") and _rename_noreplace(tmp, target)):
            target = _free_name(out)
            now = _state(target)
        return target
    if now != before and not (before[0] == "empty" and now[0] == "absent"):
        return _refuse(tmp, out)
    if now[0] in ("absent", "empty"):
        if not _rename_noreplace(tmp, out):
            return _refuse(tmp, out)
        return out
    # --overwrite of a folder twinrotor wrote: swap, then remove the old files it listed
    old = Path(tempfile.mkdtemp(prefix=f"{STAGING_PREFIX}{out.name}-old-", dir=out.parent))
    os.rename(out, old / "folder")
    os.rename(tmp, out)
    assert manifest is not None
    remove_own(old / "folder", manifest)
    try:
        (old / "folder").rmdir()
        old.rmdir()
    except OSError:  # something appeared meanwhile: keep it, visibly
        kept = _free_name(out.with_name(f"{out.name}-previous"))
        os.rename(old / "folder", kept)
        old.rmdir()
        warnings.warn(f"files added to {out} during the run were kept in {kept}", stacklevel=3)
    return out


def _refuse(tmp: Path, out: Path) -> Path:
    kept = _free_name(out)
    os.rename(tmp, kept)
    raise FolderError(f"output folder {str(out)!r} appeared or changed during this run "
                      f"(another run writing there?); it was left as it is and this run's "
                      f"files are in {str(kept)!r}")


class FolderLock:
    """``LOCK`` in a folder written in place (a Monte Carlo study): one run at a time.

    Created with O_EXCL; a lock whose process is gone (kill -9) is taken over.
    """

    def __init__(self, folder: Path):
        self.path = Path(folder) / LOCK

    def __enter__(self) -> FolderLock:
        info = json.dumps({"pid": os.getpid(), "host": socket.gethostname()})
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o666)
            except FileExistsError:
                try:
                    held = json.loads(self.path.read_text())
                except (OSError, ValueError):
                    held = {}
                if held.get("host") == socket.gethostname() and not _alive(
                        int(held.get("pid", -1))):
                    self.path.unlink(missing_ok=True)  # left by a killed run
                    continue
                raise FolderError(f"another twinrotor run (pid {held.get('pid', '?')}) is "
                                  f"writing into {str(self.path.parent)!r}") from None
            with os.fdopen(fd, "w") as fh:
                fh.write(info)
            return self
        raise FolderError(f"cannot lock {str(self.path.parent)!r}")

    def __exit__(self, *exc) -> None:
        self.path.unlink(missing_ok=True)
