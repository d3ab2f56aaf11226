"""atomic_write: the one way the engine writes files (temporary file, rename onto regular files or new paths)."""

from __future__ import annotations

import os
import stat

import pytest

from torch_causal_pc.core.files import atomic_write, check_output_path
from torch_causal_pc.errors import CircuitError, OutputPathError


def _temporaries(directory):
    return [p.name for p in directory.iterdir() if p.name.startswith(".")]


def test_writes_through_a_temporary_file_with_the_targets_suffix(tmp_path):
    seen = []

    def write(temporary):
        seen.append(temporary)
        assert temporary.parent == tmp_path and temporary.suffix == ".json" and temporary.name.startswith(".out.json")
        temporary.write_text("{}")

    assert atomic_write(tmp_path / "out.json", write) == tmp_path / "out.json"
    assert (tmp_path / "out.json").read_text() == "{}" and not seen[0].exists() and not _temporaries(tmp_path)


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "model.bin"
    target.write_text("old")

    def fail(temporary):
        temporary.write_text("half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        atomic_write(target, fail)
    assert target.read_text() == "old" and not _temporaries(tmp_path)


def test_refuses_what_is_not_a_regular_file_also_if_it_appears_while_writing(tmp_path):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(OutputPathError, match="is a FIFO; refusing"):
        atomic_write(fifo, lambda t: t.write_text("x"))
    with pytest.raises(OutputPathError, match="is a directory"):
        check_output_path(tmp_path)
    assert issubclass(OutputPathError, CircuitError)
    target = tmp_path / "late"

    def race(temporary):
        temporary.write_text("x")
        os.mkfifo(target)  # something that is not a file takes the name meanwhile

    with pytest.raises(OutputPathError, match="is a FIFO"):
        atomic_write(target, race)
    assert stat.S_ISFIFO(os.lstat(target).st_mode) and not _temporaries(tmp_path)


def test_permissions_follow_the_umask_or_the_replaced_file(tmp_path):
    old = os.umask(0o027)
    try:
        atomic_write(tmp_path / "a", lambda t: t.write_text("x"))
        assert stat.S_IMODE(os.stat(tmp_path / "a").st_mode) == 0o640
        os.chmod(tmp_path / "a", 0o604)
        atomic_write(tmp_path / "a", lambda t: t.write_text("y"))
        assert stat.S_IMODE(os.stat(tmp_path / "a").st_mode) == 0o604
    finally:
        os.umask(old)


def test_a_missing_directory_is_an_os_error_naming_the_target(tmp_path):
    target = tmp_path / "no" / "such" / "file"
    with pytest.raises(FileNotFoundError) as raised:
        atomic_write(target, lambda t: t.write_text("x"))
    assert raised.value.filename == str(target) and ".tmp" not in str(raised.value)


def test_a_write_error_on_the_temporary_file_names_the_target(tmp_path):
    def full_disk(temporary):
        raise OSError(28, "No space left on device", str(temporary))

    with pytest.raises(OSError, match="No space left on device") as raised:
        atomic_write(tmp_path / "out.csv", full_disk)
    assert raised.value.filename == str(tmp_path / "out.csv") and list(tmp_path.iterdir()) == []
    with pytest.raises(PermissionError, match="elsewhere: ./x."):  # any other error passes unchanged
        atomic_write(tmp_path / "out.csv", lambda t: (_ for _ in ()).throw(PermissionError(13, "elsewhere", "/x")))
