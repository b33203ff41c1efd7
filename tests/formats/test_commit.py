"""formats._commit: the one atomic commit every writer goes through."""

from __future__ import annotations

import os

import pytest

from mocanet_anim.errors import FormatError, InputError
from mocanet_anim.formats import _commit, registry


def test_commit_writes_every_file(tmp_path):
    files = {tmp_path / "a.gltf": b"{}", tmp_path / "a.bin": b"\0\1"}
    assert _commit.commit(files) == list(files)
    assert (tmp_path / "a.gltf").read_bytes() == b"{}" and (tmp_path / "a.bin").read_bytes() == b"\0\1"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.bin", "a.gltf"]  # no temporary left


def test_a_failed_write_leaves_nothing_and_keeps_old_files(tmp_path, monkeypatch):
    old = tmp_path / "a.gltf"
    old.write_bytes(b"old")
    real_fsync = os.fsync
    calls = []

    def failing_fsync(fd):
        calls.append(fd)
        if len(calls) == 2:  # the second file fails
            raise OSError(28, "No space left on device")
        real_fsync(fd)

    monkeypatch.setattr(_commit.os, "fsync", failing_fsync)
    with pytest.raises(
        FormatError, match=r"a\.gltf: could not write the file \(No space left on device\); nothing was written"
    ):
        _commit.write_files({old: b"new", tmp_path / "a.bin": b"bin"}, old)
    assert old.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.gltf"]


def test_a_missing_folder_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        _commit.commit({tmp_path / "no" / "a.bvh": b""})


def test_the_registry_uses_the_one_commit():
    assert registry.commit is _commit.commit
