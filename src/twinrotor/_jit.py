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
    except OSError:
        return  # unwritable: numba falls back to __pycache__ next to the sources
    numba.config.CACHE_DIR = str(folder)


_configure_cache()
