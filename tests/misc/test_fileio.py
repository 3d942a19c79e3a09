"""Atomic outputs: all or nothing, no silent overwrite, ordinary permissions."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from cropline.errors import InputError
from cropline.fileio import atomic_dir, atomic_open, atomic_path


def test_atomic_open_leaves_nothing_on_failure(tmp_path: Path) -> None:
    target = tmp_path / "out.csv"
    with pytest.raises(RuntimeError), atomic_open(target) as fh:
        fh.write("half")
        raise RuntimeError("killed")
    assert not target.exists() and list(tmp_path.iterdir()) == []


def test_outputs_get_umask_permissions(tmp_path: Path) -> None:
    mask = os.umask(0o022)
    try:
        with atomic_open(tmp_path / "a.txt") as fh:
            fh.write("x")
        with atomic_path(tmp_path / "b.bin") as p:
            p.write_bytes(b"x")
        with atomic_dir(tmp_path / "run", force=False) as d:
            (d / "c.txt").write_text("x")
    finally:
        os.umask(mask)
    assert (tmp_path / "a.txt").stat().st_mode & 0o777 == 0o644
    assert (tmp_path / "b.bin").stat().st_mode & 0o777 == 0o644
    assert (tmp_path / "run").stat().st_mode & 0o777 == 0o755


def test_atomic_dir_keeps_the_old_folder_on_failure_and_needs_force(tmp_path: Path) -> None:
    out = tmp_path / "run"
    with atomic_dir(out, force=False) as d:
        (d / "old.txt").write_text("old")
    with pytest.raises(InputError, match="--force"), atomic_dir(out, force=False):
        pass
    with pytest.raises(RuntimeError), atomic_dir(out, force=True) as d:
        (d / "new.txt").write_text("new")
        raise RuntimeError("crash")
    assert (out / "old.txt").read_text() == "old" and not (out / "new.txt").exists()
    with atomic_dir(out, force=True) as d:
        (d / "new.txt").write_text("new")
    assert sorted(p.name for p in out.iterdir()) == [".cropline-output", "new.txt"]
