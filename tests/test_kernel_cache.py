"""The kernel cache folders of other source versions are removed after a month unused."""

from __future__ import annotations

import os
import time

from twinrotor import _jit


def _folder(parent, name: str, age_days: float):
    path = parent / name
    (path / "simulation_0123").mkdir(parents=True)
    (path / "simulation_0123" / "kernel.span_loop-77.py311.nbi").write_bytes(b"x")
    stamp = time.time() - age_days * 86400.0
    os.utime(path, (stamp, stamp))
    return path


def test_only_old_kernel_folders_of_other_versions_go(tmp_path):
    current = _folder(tmp_path, "kernels-00000000000000aa", 400.0)  # this version's
    old = _folder(tmp_path, "kernels-00000000000000bb", _jit.UNUSED_DAYS + 1.0)
    recent = _folder(tmp_path, "kernels-00000000000000cc", _jit.UNUSED_DAYS - 1.0)
    other = _folder(tmp_path, "kernels-not-ours", 400.0)  # not a name twinrotor gives
    removed = _jit.prune_unused(tmp_path, keep=current)
    assert removed == [old]
    assert not old.exists()
    assert current.exists() and recent.exists() and other.exists()


def test_importing_twinrotor_marks_its_folder_as_used():
    folder = _jit.numba.config.CACHE_DIR
    assert os.path.basename(folder).startswith("kernels-")
    stamp = time.time() - 400 * 86400.0
    os.utime(folder, (stamp, stamp))
    _jit._configure_cache()  # what every import of twinrotor does
    assert folder == _jit.numba.config.CACHE_DIR
    assert time.time() - os.stat(folder).st_mtime < 3600.0


def test_a_missing_parent_removes_nothing(tmp_path):
    assert _jit.prune_unused(tmp_path / "absent", keep=tmp_path / "x") == []


def test_a_folder_with_other_files_is_kept(tmp_path):
    current = _folder(tmp_path, "kernels-00000000000000aa", 0.0)
    mixed = _folder(tmp_path, "kernels-00000000000000dd", 400.0)
    (mixed / "notes.txt").write_text("a user's file")
    stamp = time.time() - 400 * 86400.0
    os.utime(mixed, (stamp, stamp))
    assert _jit.prune_unused(tmp_path, keep=current) == []
    assert (mixed / "notes.txt").exists()
