"""Opening the files users give moma (demonstrations, experts, policies), with one set of checks.

Every reader of a user-given path goes through ``open_regular``: it resolves links, opens without
blocking, and refuses anything that is not a regular file, so that a FIFO (which would block
forever), a device (``/dev/zero`` never ends), a link loop or an unreadable file each give a
``DataError`` saying what actually happened, with the path, before any work. The checks run on the
opened descriptor (``fstat``), not on the name, so the file cannot be swapped between the check
and the read.

``read_member`` reads one member of a zip with its declared size checked against the file's, and
``sha256_hex`` the digest moma pins the paper's released files by.

Every read is bounded before anything is allocated: a zip member may inflate to at most what moma
reads from one file, and what a file's data implies in all (its members, or the arrays its headers
declare) must fit that budget too, ``ReadBudget``. The budget is 2 GB (``DEFAULT_MAX_READ_BYTES``),
raised or lowered with the environment variable ``MOMA_MAX_READ_BYTES`` (bytes, or with a K, M or G
suffix), and never more than the memory this machine has available. A refusal is one
``DataError`` naming the file, what it would need and the variable.
"""

from __future__ import annotations

import errno
import hashlib
import io
import os
import stat
import struct
import zipfile
import zlib
from pathlib import Path
from typing import BinaryIO

from moma.errors import ConfigError, DataError

#: What reading a damaged zip can raise besides BadZipFile: a bad deflate stream (zlib.error), a
#: flipped compression method (NotImplementedError), a flipped encryption flag (RuntimeError), a
#: truncated record (struct.error, EOFError), names that do not decode (UnicodeDecodeError).
ZIP_ERRORS = (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, NotImplementedError, RuntimeError, struct.error, OverflowError)

# Deflate cannot expand more than about 1032:1; a member that declares more is lying about its size.
_MAX_DEFLATE_RATIO = 1100

_KINDS = (
    (stat.S_ISDIR, "a folder"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


#: What moma reads from one file at most, unless ``MOMA_MAX_READ_BYTES`` says otherwise.
DEFAULT_MAX_READ_BYTES = 2_000_000_000
MAX_READ_ENV = "MOMA_MAX_READ_BYTES"
_SUFFIXES = {"": 1, "K": 10**3, "M": 10**6, "G": 10**9, "T": 10**12}


def max_read_bytes() -> int:
    """The most moma reads from one file: ``MOMA_MAX_READ_BYTES`` when set, else 2 GB."""
    raw = os.environ.get(MAX_READ_ENV, "").strip()
    if not raw:
        return DEFAULT_MAX_READ_BYTES
    number, suffix = raw.upper().rstrip("B"), ""
    if number and number[-1] in _SUFFIXES:
        number, suffix = number[:-1], number[-1]
    try:
        value = int(float(number) * _SUFFIXES[suffix]) if number else -1
    except (ValueError, OverflowError):
        value = -1
    if value < 1:
        raise ConfigError(f"{MAX_READ_ENV}={raw!r}: expected a positive number of bytes (such as 4000000000 or 4G)")
    return value


def _available_memory() -> int | None:
    """MemAvailable of /proc/meminfo in bytes (None where there is none: not Linux)."""
    try:
        with open("/proc/meminfo", "rb") as handle:
            for line in handle:
                if line.startswith(b"MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def _gb(nbytes: int) -> str:
    return f"{nbytes / 1e9:.2f} GB" if nbytes >= 10**7 else f"{nbytes} bytes"


class ReadBudget:
    """What may still be allocated for one file (``max_read_bytes`` unless ``limit`` is given).

    ``take(nbytes, what)`` charges it before the allocation, refusing with a ``DataError`` that
    names ``path``, ``what``, the total and ``MOMA_MAX_READ_BYTES`` when the file would need more
    than the budget, or than the memory available."""

    def __init__(self, path: str | os.PathLike, limit: int | None = None):
        self.path, self.limit, self.used = path, max_read_bytes() if limit is None else int(limit), 0

    def take(self, nbytes: int, what: str, where: str | os.PathLike | None = None) -> None:
        """Charge ``nbytes`` for ``what`` (of ``where``, a part of the file; the file by default)."""
        where = self.path if where is None else where
        total = self.used + int(nbytes)
        if total > self.limit:
            raise DataError(
                f"{where}: {what} would need {_gb(int(nbytes))}"
                + (f" ({_gb(total)} for the file)" if self.used else "")
                + f", more than moma reads from one file ({_gb(self.limit)}); if the file is genuine, "
                f"raise the limit with the environment variable {MAX_READ_ENV}=<bytes>"
            )
        available = _available_memory() if nbytes > 64 << 20 else None
        if available is not None and total > available:
            raise DataError(f"{where}: {what} would need {_gb(total)}, more than this machine's available memory "
                            f"({_gb(available)}); free memory or use a machine with more")
        self.used = total


def open_regular(path: str | os.PathLike, kind: str = "file", expected: str | None = None) -> BinaryIO:
    """Open ``path`` for binary reading, or raise ``DataError`` saying why it cannot be read.

    ``kind`` names the file in "no such ..." messages; ``expected`` says what should be there.
    """
    path = Path(path)
    hint = f", expected {expected}" if expected else ""
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_BINARY", 0)
    try:
        fd = os.open(path, flags)  # O_NONBLOCK: opening a FIFO returns at once instead of waiting for a writer
    except OSError as err:
        raise DataError(_open_error(path, err, kind, hint)) from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            what = next((name for test, name in _KINDS if test(info.st_mode)), "not a regular file")
            raise DataError(f"{path}: is {what}, not a regular file{hint}")
        if hasattr(os, "set_blocking"):
            os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def _open_error(path: Path, err: OSError, kind: str, hint: str) -> str:
    if err.errno == errno.ELOOP:
        return f"{path}: too many levels of symbolic links (a link loop){hint}"
    if err.errno in (errno.ENOENT, errno.ENOTDIR):
        if os.path.islink(path):
            return f"{path}: no such {kind}: it is a symbolic link to {os.readlink(path)!r}, which does not exist{hint}"
        return f"{path}: no such {kind}{hint}"
    if err.errno in (errno.EACCES, errno.EPERM):
        return f"{path}: permission denied: this user cannot read it{hint}"
    if err.errno == errno.EISDIR:
        return f"{path}: is a folder, not a regular file{hint}"
    return f"{path}: cannot open it ({err.strerror or err}){hint}"


def read_all(path: str | os.PathLike, kind: str = "file", expected: str | None = None, budget: ReadBudget | None = None) -> bytes:
    """The whole of a regular file, checked by ``open_regular``, its size charged to ``budget``
    (a fresh ``ReadBudget`` when not given) before it is read."""
    budget = ReadBudget(path) if budget is None else budget
    with open_regular(path, kind, expected) as handle:
        size = os.fstat(handle.fileno()).st_size
        budget.take(size, "reading it whole")
        try:
            data = handle.read(budget.limit - budget.used + size + 1)
        except OSError as err:
            raise DataError(f"{path}: cannot read it ({err.strerror or err})") from None
        if len(data) > size:  # it grew while being read
            budget.take(len(data) - size, "reading it whole")
        return data


def open_zip(handle: BinaryIO, path: str | os.PathLike, expected: str) -> zipfile.ZipFile:
    """A zip archive over an opened file; ``DataError`` saying it is not ``expected`` otherwise."""
    try:
        return zipfile.ZipFile(handle)
    except ZIP_ERRORS as err:
        raise DataError(f"{path}: truncated or corrupt file, not {expected} ({err})") from None


def check_member_size(zf: zipfile.ZipFile, path: str | os.PathLike, name: str, limit: int | None = None,
                      budget: ReadBudget | None = None) -> zipfile.ZipInfo:
    """The member's ``ZipInfo`` once its declared size is believable: within what its compressed
    bytes can hold, within the archive, under ``limit`` bytes when given, and within ``budget``
    (charged with it; without one, within ``max_read_bytes``)."""
    try:
        info = zf.getinfo(name)
    except KeyError:
        raise DataError(f"{path}: member '{name}' is missing") from None
    archive_size = _archive_size(zf)
    if info.compress_size > archive_size:
        raise DataError(f"{path}: member '{name}' declares {info.compress_size} compressed bytes, the file has {archive_size}")
    most = info.compress_size * (_MAX_DEFLATE_RATIO if info.compress_type != zipfile.ZIP_STORED else 1)
    if info.file_size > most:
        raise DataError(
            f"{path}: member '{name}' declares {info.file_size} bytes, more than its {info.compress_size} stored bytes can hold"
        )
    if limit is not None and info.file_size > limit:
        raise DataError(f"{path}: member '{name}' is {info.file_size} bytes, expected at most {limit}")
    (ReadBudget(path) if budget is None else budget).take(info.file_size, f"member '{name}'", where=path)
    return info


def check_zip_budget(zf: zipfile.ZipFile, path: str | os.PathLike, budget: ReadBudget | None = None) -> int:
    """Check every member of ``zf`` as ``check_member_size`` does, their sizes charged to one
    budget (a fresh one when not given): call it before handing a zip to a reader that inflates
    it whole (``torch.load``, SB3's ``load``). Returns the total inflated size."""
    budget = ReadBudget(path) if budget is None else budget
    start = budget.used
    try:
        infos = zf.infolist()
    except ZIP_ERRORS as err:
        raise DataError(f"{path}: truncated or corrupt zip ({err})") from None
    for info in infos:
        check_member_size(zf, path, info.filename, budget=budget)
    return budget.used - start


def check_zip_file(path: str | os.PathLike, expected: str = "a zip archive") -> int:
    """``check_zip_budget`` for the zip at ``path`` (opened with ``open_regular``): the check to
    run before a reader that takes the path itself, such as SB3's ``load``."""
    with open_regular(path, expected=expected) as handle, open_zip(handle, path, expected) as zf:
        return check_zip_budget(zf, path)


def read_member(zf: zipfile.ZipFile, path: str | os.PathLike, name: str, limit: int | None = None,
                budget: ReadBudget | None = None) -> bytes:
    """The bytes of one zip member, its size checked first (``check_member_size``)."""
    info = check_member_size(zf, path, name, limit, budget)
    try:
        return zf.read(info)
    except ZIP_ERRORS as err:
        raise DataError(f"{path}: member '{name}' is truncated or corrupt ({err})") from None


def read_weights(zf: zipfile.ZipFile, path: str | os.PathLike, name: str, budget: ReadBudget | None = None) -> dict:
    """A torch state dict from a zip member, loaded with ``weights_only=True`` (no code runs)."""
    import pickle

    import torch

    budget = ReadBudget(path) if budget is None else budget
    data = read_member(zf, path, name, budget=budget)
    check_zip_bytes(data, f"{path}: member '{name}'", budget)
    try:
        state = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, KeyError, IndexError, TypeError, AttributeError, *ZIP_ERRORS) as err:
        reason = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise DataError(f"{path}: member '{name}' is not a plain state dict of tensors ({reason})") from None
    if not isinstance(state, dict) or not all(isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state.items()):
        raise DataError(f"{path}: member '{name}' is not a state dict (names to tensors)")
    return state


def check_zip_bytes(data: bytes, name: str | os.PathLike, budget: ReadBudget | None = None) -> None:
    """Check what a reader that inflates the zip in ``data`` whole would allocate (``torch.load``:
    torch's format is a zip, and torch inflates deflated members too; SB3's ``load`` of bytes)
    against ``budget`` before it runs. Data that is not a zip is left to that reader to refuse
    (torch's legacy format holds no compressed parts)."""
    try:
        zf = zipfile.ZipFile(io.BytesIO(data))
    except ZIP_ERRORS:
        return
    with zf:
        check_zip_budget(zf, name, budget)


def sha256_hex(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _archive_size(zf: zipfile.ZipFile) -> int:
    handle = zf.fp
    try:
        return os.fstat(handle.fileno()).st_size
    except (AttributeError, OSError, io.UnsupportedOperation):
        position = handle.tell()
        size = handle.seek(0, os.SEEK_END)
        handle.seek(position)
        return size
