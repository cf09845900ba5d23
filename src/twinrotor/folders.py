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
- A folder written in place (a Monte Carlo study, a rig run) holds a lock,
  ``.twinrotor-lock`` (pid, host), while it is written. A live lock is never broken: every
  command refuses such a folder, with or without ``--overwrite``, and a staged run refuses
  the final move into it. A lock whose process is gone (kill -9) is *stale*: in a folder
  holding nothing else it is taken over; otherwise ``--overwrite`` is refused in one line
  saying how to release the folder (delete the lock), and only ``montecarlo --resume``,
  whose job it is to finish a killed study, takes it over.
- ``--overwrite`` removes only the files the manifest lists *inside* the folder: a
  manifest naming an absolute path, a ``..`` or a path through a symbolic link that leaves
  the folder is refused (nothing is removed).
- ``--overwrite`` never removes a file the command reads (``inputs``: its config, the
  program file the config names, the logs it fits): such a folder is refused.
- Nothing is removed before the new run has a result: a staged run swaps folders at the
  end, a run written in place (:class:`LiveFolder`) at its first result.
"""

from __future__ import annotations

import contextlib
import errno
import glob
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
from pathlib import Path, PurePosixPath

__all__ = [
    "MANIFEST",
    "STALE_AFTER_S",
    "FolderError",
    "FolderLock",
    "LiveFolder",
    "SetAside",
    "Staging",
    "atomic_folder",
    "check_out_folder",
    "clean_stale",
    "read_manifest",
    "remove_own",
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
    files = data.get("files")
    if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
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
    own = (set(manifest["files"]) | {MANIFEST} if manifest else set()) | {LOCK}
    return [f for f in _listing(folder)
            if f not in own and not (manifest and Path(f).name.startswith(".tmp-"))]


# --- locks ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class LockHolder:
    """Who holds a folder's lock: ``alive`` unless its process is gone (same host)."""

    pid: int | None
    host: str | None
    alive: bool
    token: str | None = None

    @property
    def ours(self) -> bool:
        """Held by this process (a study checking its own folder again under the lock)."""
        return self.pid == os.getpid() and self.host == socket.gethostname()

    def describe(self) -> str:
        if self.pid is None:
            return "an unreadable lock"
        here = self.host == socket.gethostname()
        return f"pid {self.pid}" + ("" if here else f" on {self.host}")


def _alive(pid: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except OverflowError:  # no such process can exist
        return False
    return True


def lock_holder(folder: Path) -> LockHolder | None:
    """The holder of ``folder``'s lock, or None without one.

    A lock is written whole before it appears (:func:`_try_lock`), so one that cannot be
    read is not a live run's: it counts as stale. A lock of another host is taken as live
    (its process cannot be checked from here).
    """
    path = Path(folder) / LOCK
    if not path.is_file():
        return None
    try:
        info = json.loads(path.read_text())
        pid, host = int(info["pid"]), str(info["host"])
    except (OSError, ValueError, TypeError, KeyError):
        return LockHolder(None, None, False)
    alive = host != socket.gethostname() or _alive(pid)
    return LockHolder(pid, host, alive, info.get("token") if isinstance(info, dict) else None)


def _lock_info(token: str) -> str:
    return json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "since": time.time(),
                       "token": token})


def _try_lock(folder: Path, token: str = "") -> bool:
    """Create ``folder``'s lock, whole, if there is none (True); False if there is one."""
    folder = Path(folder)
    tmp = folder / f".tmp-{LOCK}-{uuid.uuid4().hex}"
    tmp.write_text(_lock_info(token))
    try:
        os.link(tmp, folder / LOCK)  # atomic, and fails if the lock exists
        return True
    except FileExistsError:
        return False
    except OSError:  # a file system without hard links: exclusive create instead
        try:
            fd = os.open(folder / LOCK, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o666)
        except FileExistsError:
            return False
        with os.fdopen(fd, "w") as fh:
            fh.write(_lock_info(token))
        return True
    finally:
        tmp.unlink(missing_ok=True)


def _busy(folder: Path, holder: LockHolder) -> str:
    return (f"another twinrotor run ({holder.describe()}) is writing into {str(folder)!r}; "
            "nothing was changed: wait for it to end or choose another --out")


def _stale(folder: Path, holder: LockHolder, manifest: dict | None) -> str:
    study = manifest is not None and manifest.get("command") == "montecarlo"
    finish = " (or finish the study with --resume)" if study else ""
    who = (f"a twinrotor run (pid {holder.pid}) that is no longer running"
           if holder.pid is not None else "a twinrotor run")
    return (f"output folder {str(folder)!r} holds the lock of {who}: its files may be "
            f"unfinished and were left as they are; delete {str(Path(folder) / LOCK)!r} to "
            f"release the folder{finish}")


# --- checks ----------------------------------------------------------------------------------


def _outside(folder: Path, rel) -> bool:
    """Whether manifest entry ``rel`` does not name a path inside ``folder``."""
    if not isinstance(rel, str) or not rel or "\x00" in rel or "\\" in rel:
        return True
    parts = PurePosixPath(rel).parts
    if rel.startswith("/") or not parts or ".." in parts or parts == (".",):
        return True
    root = Path(folder).resolve()
    target = Path(folder, *parts)
    parent = target.parent.resolve()  # a symbolic link on the way must stay inside
    if parent != root and root not in parent.parents:
        return True
    return rel.endswith("/") and target.is_symlink()


def check_manifest(folder: Path, manifest: dict) -> None:
    """Refuse a manifest naming anything outside ``folder`` (a FolderError naming it)."""
    for rel in manifest["files"]:
        if _outside(folder, rel):
            raise FolderError(f"the manifest of {str(folder)!r} lists {rel!r}, which is not "
                              "inside the folder; nothing was removed (delete "
                              f"{str(Path(folder) / MANIFEST)!r} if you did not write it)")


def input_files(config, cfg=None) -> list[Path]:
    """The files a run reads for its config: the TOML files (a path, a list of them or
    None) and the program file of a ``[controller] kind = "program"`` (``cfg``, the
    loaded config)."""
    from twinrotor.config import config_paths

    files = config_paths(config)
    program = getattr(getattr(cfg, "controller", None), "file", None)
    if program:
        files.append(Path(program))
    return files


def check_inputs(out: Path, inputs) -> None:
    """Refuse an output folder or file that is, or holds, one of ``inputs``."""
    target = Path(out).resolve()
    for path in inputs or ():
        resolved = Path(path).resolve()
        if resolved == target or target in resolved.parents:
            raise FolderError(f"--overwrite would remove {str(path)!r}, which this command "
                              f"reads; nothing was changed: choose another --out")


def _entries(folder: Path) -> list[Path]:
    """What ``folder`` holds besides its lock."""
    return [p for p in folder.iterdir() if not (p.name == LOCK and p.is_file())]


def check_out_folder(out: Path, *, overwrite: bool = False, resume: bool = False,
                     inputs=()) -> dict | None:
    """Refuse an output folder this run must not write; returns its manifest (if any).

    Called before any work. An absent or empty folder is fine; an existing one needs
    ``overwrite`` (or ``resume``), must hold only twinrotor's files, a manifest that names
    only paths inside it, none of ``inputs`` (the files the command reads) and no live
    lock but this process's own (see the module docstring for stale ones).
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
    if not out.exists():
        return None
    holder = lock_holder(out)
    if holder is not None and holder.ours:
        holder = None
    if holder is not None and holder.alive:
        raise FolderError(_busy(out, holder))
    if not _entries(out):  # empty, or only a stale lock (nothing to lose: taken over)
        return None
    manifest = read_manifest(out)
    if not (overwrite or resume):
        raise FolderError(f"output folder {str(out)!r} exists and is not empty "
                          "(use --overwrite to replace it)")
    if manifest is not None:
        check_manifest(out, manifest)
    foreign = _foreign(out, manifest)
    if foreign:
        raise FolderError(
            f"output folder {str(out)!r} holds files twinrotor did not write "
            f"({', '.join(foreign[:3])}{', ...' if len(foreign) > 3 else ''}); "
            "nothing was replaced: choose another --out")
    if holder is not None and not resume:
        raise FolderError(_stale(out, holder, manifest))
    if overwrite:
        check_inputs(out, inputs)
    return manifest


def remove_own(folder: Path, manifest: dict) -> None:
    """Delete the files ``manifest`` lists in ``folder``, then its folders left empty.

    Every entry is checked first (:func:`check_manifest`): one that leaves the folder
    refuses the whole removal, before anything is deleted.
    """
    folder = Path(folder)
    check_manifest(folder, manifest)
    for rel in [*manifest["files"], MANIFEST, LOCK]:
        path = folder / rel
        if not rel.endswith("/") and (path.is_symlink() or not path.is_dir()):
            path.unlink(missing_ok=True)
    for rel in sorted((f for f in manifest["files"] if f.endswith("/")),
                      key=lambda f: -f.count("/")):
        with contextlib.suppress(OSError):  # not empty: it holds something not ours
            (folder / rel).rmdir()


class SetAside:
    """An earlier run's files moved out of the way of a run written in place
    (``montecarlo --overwrite``), kept until the new run has its first result.

    The files its ``manifest`` lists are moved into a staging folder beside ``folder``
    (with its marker: :func:`clean_stale` removes it only once this process is gone and
    the grace period has passed); the folder's lock stays. :meth:`drop` removes them once
    the new run has a result; :meth:`restore` puts them back, over what the new run wrote
    (``written``, relative paths), if it ends before that.
    """

    def __init__(self, folder: Path, manifest: dict):
        self.folder = Path(folder)
        check_manifest(self.folder, manifest)
        self.tmp = _stage(self.folder, "own")
        self.moved: list[str] = []
        try:
            for rel in [*manifest["files"], MANIFEST]:
                src = self.folder / rel
                if rel.endswith("/") or not (src.is_symlink() or src.is_file()):
                    continue
                (self.tmp / rel).parent.mkdir(parents=True, exist_ok=True)
                os.rename(src, self.tmp / rel)
                self.moved.append(rel)
            self.dirs = sorted((f for f in manifest["files"] if f.endswith("/")),
                               key=lambda f: -f.count("/"))
            for rel in self.dirs:
                with contextlib.suppress(OSError):  # not empty: it holds something not ours
                    (self.folder / rel).rmdir()
        except BaseException:
            self.restore()
            raise

    def drop(self) -> None:
        """The new run has a result: remove the earlier run's files."""
        shutil.rmtree(self.tmp, ignore_errors=True)

    def restore(self, written=()) -> None:
        """The new run ended without a result: remove what it wrote (``written``), put
        the earlier run's files back."""
        for rel in sorted(written, key=lambda f: -f.count("/")):
            if rel in (LOCK, MANIFEST) or _outside(self.folder, rel):
                continue
            path = self.folder / rel
            with contextlib.suppress(OSError):
                path.rmdir() if rel.endswith("/") else path.unlink()
        for rel in self.moved:
            (self.folder / rel).parent.mkdir(parents=True, exist_ok=True)
            os.replace(self.tmp / rel, self.folder / rel)
        self.drop()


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
    """What ``out`` is now: ('absent'|'empty'|'own'|'other', run id); a lock alone is
    'empty' (who holds it is checked at the move)."""
    if not out.exists():
        return "absent", None
    if out.is_dir() and not _entries(out):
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


def _stage(out: Path, before: str) -> Path:
    """A new staging folder beside ``out``, with the marker and ``out``'s mode."""
    clean_stale(out.parent)
    tmp = Path(tempfile.mkdtemp(prefix=f"{STAGING_PREFIX}{out.name}-", dir=out.parent))
    try:
        mode = 0o777 & ~_umask()
        if before in ("empty", "own"):
            mode = stat.S_IMODE(out.stat().st_mode)
        os.chmod(tmp, mode)
        (tmp / MARKER).write_text(json.dumps({"pid": os.getpid(),
                                              "host": socket.gethostname(),
                                              "started": time.time()}))
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return tmp


@contextmanager
def atomic_folder(out: Path | None, *, command: str = "run", overwrite: bool = False,
                  default_root: Path = Path("twinrotor-out"), inputs=()) -> Iterator[Staging]:
    """Stage a run's folder; it becomes ``out`` if the block finishes without error.

    ``out=None`` takes the default name ``default_root/COMMAND-TIME`` (made unique at the
    move). ``inputs``: the files the command reads (never removed). See the module
    docstring for the rules.
    """
    default = out is None
    if default:
        out = Path(default_root) / f"{command}-{time.strftime('%Y%m%d-%H%M%S')}"
    out = Path(out)
    manifest = None if default else check_out_folder(out, overwrite=overwrite, inputs=inputs)
    before = ("absent", None) if default else _state(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = _stage(out, before[0])
    staging = Staging(tmp, out, command)
    try:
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
        while not (now[0] in ("absent", "empty") and lock_holder(target) is None
                   and _rename_noreplace(tmp, target)):
            target = _free_name(out)
            now = _state(target)
        return target
    if now != before and not (before[0] == "empty" and now[0] == "absent"):
        return _refuse(tmp, out)
    if now[0] == "absent":
        if not _rename_noreplace(tmp, out):
            return _refuse(tmp, out)
        return out
    if now[0] not in ("empty", "own"):
        return _refuse(tmp, out)
    # --overwrite of a folder twinrotor wrote (or an empty one): held while swapped, then
    # the old files it listed are removed
    if not _lock_for_swap(out, take_stale=now[0] == "empty"):
        return _refuse(tmp, out)
    _swap(tmp, out, manifest if now[0] == "own" else None)
    return out


def _lock_for_swap(out: Path, *, take_stale: bool) -> bool:
    """Lock ``out`` for the swap: False if another run holds it (or held it and was
    killed, unless ``take_stale``: a folder holding nothing else)."""
    for _ in range(2):
        if _try_lock(out, "swap"):
            return True
        holder = lock_holder(out)
        if holder is not None and (holder.alive or not take_stale):
            return False
        (out / LOCK).unlink(missing_ok=True)
    return False


def _swap(tmp: Path, out: Path, manifest: dict | None) -> None:
    """Put folder ``tmp`` in place of ``out`` (locked by this process), then remove the
    files of ``out`` its ``manifest`` lists; anything else found there is kept beside."""
    old = Path(tempfile.mkdtemp(prefix=f"{STAGING_PREFIX}{out.name}-old-", dir=out.parent))
    os.rename(out, old / "folder")
    try:
        os.rename(tmp, out)
    except OSError:  # something took the name meanwhile: put the old folder back
        if _rename_noreplace(old / "folder", out):
            old.rmdir()
        raise
    remove_own(old / "folder", manifest or {"files": []})
    try:
        (old / "folder").rmdir()
        old.rmdir()
    except OSError:  # something appeared meanwhile: keep it, visibly
        kept = _free_name(out.with_name(f"{out.name}-previous"))
        os.rename(old / "folder", kept)
        old.rmdir()
        warnings.warn(f"files added to {out} during the run were kept in {kept}", stacklevel=4)


def _refuse(tmp: Path, out: Path) -> Path:
    kept = _free_name(out)
    os.rename(tmp, kept)
    raise FolderError(f"output folder {str(out)!r} appeared or changed during this run "
                      f"(another run writing there?); it was left as it is and this run's "
                      f"files are in {str(kept)!r}")


class FolderLock:
    """``LOCK`` in a folder written in place (a Monte Carlo study): one run at a time.

    Created whole and exclusively; a lock whose process is gone (kill -9) is taken over
    (callers check the folder first: see :func:`check_out_folder`).
    """

    def __init__(self, folder: Path):
        self.path = Path(folder) / LOCK
        self.token = uuid.uuid4().hex

    def __enter__(self) -> FolderLock:
        folder = self.path.parent
        for _ in range(3):
            if _try_lock(folder, self.token):
                return self
            holder = lock_holder(folder)
            if holder is None:
                continue  # released meanwhile
            if holder.alive:
                raise FolderError(_busy(folder, holder))
            self.path.unlink(missing_ok=True)  # left by a killed run
        raise FolderError(f"cannot lock {str(folder)!r}")

    def __exit__(self, *exc) -> None:
        holder = lock_holder(self.path.parent)
        if holder is not None and holder.token == self.token:
            self.path.unlink(missing_ok=True)


class LiveFolder:
    """A folder written in place while a run goes (``twinrotor run``), under its lock.

    On entry ``out`` is checked (:func:`check_out_folder`), created if absent and locked
    (a second run into it is refused in one line); the run writes into a staging folder
    beside it (:attr:`dir`) until :meth:`publish`, called once its first result is on
    disk, swaps the folders (an earlier run's files listed in its manifest are removed
    only then) and the run goes on writing in place, its open files with it. A run that
    ends before publishing leaves ``out`` as it was; one killed after it leaves its files
    so far, listed in a manifest marked incomplete, and a stale lock.
    """

    def __init__(self, out: Path, *, command: str, overwrite: bool = False, inputs=()):
        self.out = Path(out)
        self.command = command
        self.overwrite = overwrite
        self.inputs = tuple(inputs)
        self.run_id = uuid.uuid4().hex
        self.published = False
        self.dir = self.out

    def __enter__(self) -> LiveFolder:
        check_out_folder(self.out, overwrite=self.overwrite, inputs=self.inputs)
        self.created = not self.out.exists()
        before = "absent" if self.created else _state(self.out)[0]
        self.out.mkdir(parents=True, exist_ok=True)
        self.lock = FolderLock(self.out)
        try:
            self.lock.__enter__()
        except BaseException:
            self._drop_created()
            raise
        try:  # again, holding the folder
            self.manifest = check_out_folder(self.out, overwrite=self.overwrite,
                                             inputs=self.inputs)
            self.dir = self.tmp = _stage(self.out, before)
        except BaseException:
            self.lock.__exit__()
            self._drop_created()
            raise
        return self

    def _drop_created(self) -> None:
        if self.created:
            with contextlib.suppress(OSError):
                self.out.rmdir()

    def write_manifest(self, files: list[str], *, complete: bool) -> None:
        write_manifest(self.dir, self.command, complete=complete, run_id=self.run_id,
                       files=files)

    def publish(self, files: list[str]) -> None:
        """The first result is in :attr:`dir`: move it into place (``files``: what the
        run writes, listed in the manifest, incomplete until :meth:`write_manifest`)."""
        self.write_manifest(files, complete=False)
        (self.tmp / LOCK).write_text(_lock_info(self.lock.token))
        (self.tmp / MARKER).unlink()
        _swap(self.tmp, self.out, self.manifest)
        self.dir, self.published = self.out, True
        with contextlib.suppress(OSError):  # the rename itself on disk (a power cut)
            fd = os.open(self.out.parent, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)

    def __exit__(self, *exc) -> None:
        if not self.published:
            shutil.rmtree(self.tmp, ignore_errors=True)
        self.lock.__exit__()
        if not self.published:
            self._drop_created()


# --- single files (twinrotor twin --record) ----------------------------------------------


def check_out_file(path: Path, *, overwrite: bool, ours, inputs=()) -> bool:
    """Refuse an output file this run must not write; True if it exists (to replace).

    The folder must exist; an existing file is replaced only with ``overwrite`` and only
    if ``ours(path)`` says twinrotor wrote it, never if it is one of ``inputs``.
    """
    path = Path(path)
    if str(path) in ("", "."):
        raise FolderError("the output file name is empty")
    if not path.parent.is_dir():
        raise FolderError(f"cannot write {str(path)!r}: folder {str(path.parent)!r} "
                          "does not exist")
    if path.is_dir():
        raise FolderError(f"{str(path)!r} is a folder, not a file")
    if not os.access(path.parent, os.W_OK | os.X_OK):
        raise FolderError(f"cannot write {str(path)!r}: folder {str(path.parent)!r} is "
                          "not writable")
    if not (path.exists() or path.is_symlink()):
        return False
    if not overwrite:
        raise FolderError(f"{str(path)!r} exists (use --overwrite to replace a file "
                          "twinrotor wrote)")
    for inp in inputs or ():
        if Path(inp).resolve() == path.resolve():
            raise FolderError(f"--overwrite would replace {str(path)!r}, which this "
                              "command reads; nothing was changed")
    if path.is_symlink() or not path.is_file() or not ours(path):
        raise FolderError(f"{str(path)!r} was not written by twinrotor; nothing was "
                          "replaced: choose another file name")
    return True


class LiveFile:
    """A file written as a run goes (``twin --record``): checked on entry
    (:func:`check_out_file`), written under a hidden name beside it until
    :meth:`publish` (its first result) renames it into place, then in place. The open
    file is locked (``flock``): a second run recording into it is refused."""

    def __init__(self, path: Path, *, overwrite: bool, ours, inputs=()):
        self.path = Path(path)
        self.replace = check_out_file(self.path, overwrite=overwrite, ours=ours,
                                      inputs=inputs)
        if self.replace:
            self._refuse_if_locked()
        self._clean_stale(ours)
        fd, name = tempfile.mkstemp(prefix=f".tmp-{self.path.name}.", dir=self.path.parent)
        os.chmod(name, 0o666 & ~_umask())
        self.tmp = Path(name)
        self.fd = fd
        self._flock(fd)
        self.published = False

    @staticmethod
    def _flock(fd: int) -> bool:
        try:
            import fcntl
        except ImportError:  # not POSIX: no lock
            return True
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            return False
        return True

    def _clean_stale(self, ours) -> None:
        """Remove hidden files of this name left by killed runs: never published (a
        published file is renamed), no longer locked (its writer is gone) and ours."""
        for tmp in self.path.parent.glob(f".tmp-{glob.escape(self.path.name)}.*"):
            try:
                fd = os.open(tmp, os.O_RDONLY)
            except OSError:
                continue
            try:
                if self._flock(fd) and ours(tmp):
                    tmp.unlink(missing_ok=True)
            finally:
                os.close(fd)

    def _refuse_if_locked(self) -> None:
        fd = os.open(self.path, os.O_RDONLY)
        try:
            if not self._flock(fd):
                raise FolderError(f"another twinrotor run is writing {str(self.path)!r}; "
                                  "nothing was changed")
        finally:
            os.close(fd)

    def write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            view = view[os.write(self.fd, view):]

    def publish(self) -> None:
        """Move the file into place (the first result is in it)."""
        if self.replace:
            self._refuse_if_locked()
            os.replace(self.tmp, self.path)
        elif not _link_noreplace(self.tmp, self.path):
            raise FolderError(f"{str(self.path)!r} appeared during this run; it was left as "
                              f"it is and this run's file is {str(self.tmp)!r}")
        self.published = True

    def discard(self) -> None:
        """Close and remove the file unless it was published."""
        os.close(self.fd)
        if not self.published:
            self.tmp.unlink(missing_ok=True)

    def close(self) -> None:
        """Close the file; one never published is removed (the file it would replace
        is kept), unless nothing was there to replace."""
        os.close(self.fd)
        if not self.published:
            if self.replace:
                self.tmp.unlink(missing_ok=True)
            else:
                with contextlib.suppress(FolderError):
                    self.publish()


def _link_noreplace(src: Path, dst: Path) -> bool:
    """Rename file ``src`` to ``dst`` unless ``dst`` exists (False then)."""
    try:
        os.link(src, dst)
    except FileExistsError:
        return False
    except OSError:  # no hard links here
        if dst.exists():
            return False
        os.rename(src, dst)
        return True
    src.unlink()
    return True
