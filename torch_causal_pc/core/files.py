"""Safe file output: every file the engine writes goes through :func:`atomic_write`.

A write goes to a temporary file in the target's directory, which is renamed onto the target only when the
write has succeeded, so a reader never sees half a file and a failed write leaves the old one. The rename
happens only onto a regular file or a new path: an existing directory, device node, FIFO or socket is refused
(renaming over ``/dev/null`` as root would replace the device). Symbolic links are followed, as ``open()``
follows them: the file they point to is what gets replaced. The written file gets ordinary permissions, those
of the file it replaces, or ``0o666`` less the umask for a new one (0644 under umask 022), not the 0600 of a
bare temporary file.

Other packages of this repository (``robot/``) call it the same way::

    atomic_write(path, lambda tmp: tmp.write_text(text))
    atomic_write(path, lambda tmp: frame.to_csv(tmp, index=False))
    atomic_write(path, lambda tmp: figure.savefig(tmp))   # the temporary name keeps the target's suffix
"""

from __future__ import annotations

import contextlib
import errno
import os
import stat
import tempfile
from collections.abc import Callable
from pathlib import Path

from ..errors import OutputPathError

_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"))


def check_output_path(path: str | os.PathLike) -> Path:
    """The file a write to ``path`` replaces or creates (symbolic links resolved), after refusing a path that
    exists and is not a regular file. Cheap: call it before long work, so a bad ``--out`` fails at once.

    Raises:
        OutputPathError: ``path`` is (or links to) a directory, device node, FIFO or socket, naming it.
        FileNotFoundError: the directory it would be written in does not exist (naming the path).
        OSError: the path cannot be inspected (e.g. a symbolic link loop).
    """
    target = Path(os.path.realpath(path))
    try:
        mode = os.stat(target).st_mode
    except FileNotFoundError:
        if not target.parent.is_dir():
            raise FileNotFoundError(errno.ENOENT, f"{os.strerror(errno.ENOENT)} (no directory {target.parent} to "
                                    "write it in)", str(target)) from None
        return target
    if not stat.S_ISREG(mode):
        kind = next((name for test, name in _KINDS if test(mode)), "not a regular file")
        via = f" (via {path})" if Path(path) != target else ""
        raise OutputPathError(f"{target}{via} is {kind}; refusing to write over it (give a file path)")
    return target


def atomic_write(path: str | os.PathLike, write: Callable[[Path], object]) -> Path:
    """Writes a file through ``write(temporary_path)`` and renames it onto ``path``; returns the target.

    ``write`` receives the path of a new, empty file in the target's directory, whose name ends with the
    target's suffix (for writers that pick a format by it), and writes the content there by any means. Only if
    it returns is the file given its permissions (those of the file it replaces, else ``0o666`` less the
    umask), flushed to disk and renamed onto the target; on any exception the temporary file is removed and
    the exception propagates, leaving the target as it was.

    Raises:
        OutputPathError: the target exists and is not a regular file (checked before writing and again
            before the rename).
        OSError: the directory is missing or not writable, the disk is full, ... (as raised).
    """
    target = check_output_path(path)
    try:
        handle, name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=f".tmp{target.suffix}")
    except OSError as error:  # e.g. a read-only directory
        raise _about(target, error) from error
    os.close(handle)
    temporary = Path(name)
    try:
        write(temporary)
        os.chmod(temporary, _permissions(target))
        with open(temporary, "rb") as written:
            os.fsync(written.fileno())
        check_output_path(target)  # what may have appeared at the target while writing
        os.replace(temporary, target)
    except BaseException as error:
        with contextlib.suppress(OSError):
            os.unlink(temporary)
        if isinstance(error, OSError) and error.filename == name:  # e.g. a full disk
            raise _about(target, error) from error
        raise
    with contextlib.suppress(OSError):  # the rename itself to disk (not every file system can)
        directory = os.open(target.parent, os.O_RDONLY)
        try:
            os.fsync(directory)
        finally:
            os.close(directory)
    return target


def _permissions(target: Path) -> int:
    try:
        return stat.S_IMODE(os.stat(target).st_mode)
    except FileNotFoundError:
        return 0o666 & ~_umask()


def _umask() -> int:
    """The process umask, read without changing it where /proc tells it (os.umask can only set it)."""
    with contextlib.suppress(OSError, ValueError):
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    current = os.umask(0o022)
    os.umask(current)
    return current


def _about(target: Path, error: OSError) -> OSError:
    """``error`` (raised on the temporary file) said of ``target``, the path the caller asked for."""
    return OSError(error.errno, error.strerror, str(target))
