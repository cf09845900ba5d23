"""Where numba keeps twinrotor's compiled kernels, keyed by the package's source.

Numba's on-disk cache (``cache=True``) checks only the timestamp of the file a kernel
is defined in, not of the kernels it calls: after an edit to, say, ``dispatch.py``, a
cached ``run_kernel`` would silently keep the old controller. Pointing numba at a cache
folder named after a hash of every source file of the package makes any edit start a
fresh cache, while an unchanged install reuses its compiled kernels across processes.

This module must be imported before any module that defines a kernel (the package's
``__init__`` does so first). A user's own NUMBA_CACHE_DIR is respected as the parent.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import time
from pathlib import Path

import numba


def _source_hash() -> str:
    digest = hashlib.sha1(numba.__version__.encode())
    root = Path(__file__).parent
    for path in sorted(root.rglob("*.py")):
        digest.update(str(path.relative_to(root)).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _configure_cache() -> None:
    parent = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "twinrotor"
    )
    folder = Path(parent) / f"kernels-{_source_hash()}"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        os.utime(folder)  # in use: see prune_unused
    except OSError:
        return  # unwritable: numba falls back to __pycache__ next to the sources
    numba.config.CACHE_DIR = str(folder)
    prune_unused(Path(parent), keep=folder)


UNUSED_DAYS = 30  # a kernels folder no process has used for this long is removed
_KERNELS = re.compile(r"kernels-[0-9a-f]{16}")


_KERNEL_FILES = (".nbi", ".nbc")  # numba's index and data files


def _holds_only_kernels(folder: str) -> bool:
    """True if every file under ``folder`` is a numba cache file: a folder that happens to
    have our name but holds anything else (a user's files) is never removed."""
    try:
        for _root, _dirs, files in os.walk(folder, onerror=_raise):
            if any(not name.endswith(_KERNEL_FILES) for name in files):
                return False
    except OSError:
        return False
    return True


def _raise(error: OSError) -> None:
    raise error


def prune_unused(parent: Path, keep: Path, days: float = UNUSED_DAYS) -> list[Path]:
    """Remove the kernel folders of other source versions (``kernels-<hash>`` in
    ``parent``) that no process has used for ``days`` days: each version of twinrotor, and
    each edit of a checkout, starts a folder of its own (about 5 MB), and nothing else
    would remove the old ones. Every import marks its own folder as used, so a version
    still installed somewhere loses its folder only after a month unused, and then
    compiles once more. A folder that holds anything but numba's cache files is kept.
    Returns the folders removed; errors leave a folder in place."""
    cutoff = time.time() - days * 86400.0
    removed = []
    try:
        entries = list(os.scandir(parent))
    except OSError:
        return removed
    for entry in entries:
        if not _KERNELS.fullmatch(entry.name) or entry.path == str(keep):
            continue
        try:
            unused = entry.is_dir(follow_symlinks=False) and entry.stat().st_mtime < cutoff
        except OSError:
            continue
        if unused and _holds_only_kernels(entry.path):
            shutil.rmtree(entry.path, ignore_errors=True)
            removed.append(Path(entry.path))
    return removed


_configure_cache()
