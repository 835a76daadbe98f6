"""Opening the files users give moma (demonstrations, experts, policies), with one set of checks.

Every reader of a user-given path goes through ``open_regular``: it resolves links, opens without
blocking, and refuses anything that is not a regular file, so that a FIFO (which would block
forever), a device (``/dev/zero`` never ends), a link loop or an unreadable file each give a
``DataError`` saying what actually happened, with the path, before any work. The checks run on the
opened descriptor (``fstat``), not on the name, so the file cannot be swapped between the check
and the read.

``read_member`` reads one member of a zip with its declared size checked against the file's, and
``sha256_hex`` the digest moma pins the paper's released files by.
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

from moma.errors import DataError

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


def read_all(path: str | os.PathLike, kind: str = "file", expected: str | None = None) -> bytes:
    """The whole of a regular file, checked by ``open_regular``."""
    with open_regular(path, kind, expected) as handle:
        try:
            return handle.read()
        except OSError as err:
            raise DataError(f"{path}: cannot read it ({err.strerror or err})") from None


def open_zip(handle: BinaryIO, path: str | os.PathLike, expected: str) -> zipfile.ZipFile:
    """A zip archive over an opened file; ``DataError`` saying it is not ``expected`` otherwise."""
    try:
        return zipfile.ZipFile(handle)
    except ZIP_ERRORS as err:
        raise DataError(f"{path}: truncated or corrupt file, not {expected} ({err})") from None


def check_member_size(zf: zipfile.ZipFile, path: str | os.PathLike, name: str, limit: int | None = None) -> zipfile.ZipInfo:
    """The member's ``ZipInfo`` once its declared size is believable: within what its compressed
    bytes can hold, within the archive, and under ``limit`` bytes when given."""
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
    return info


def read_member(zf: zipfile.ZipFile, path: str | os.PathLike, name: str, limit: int | None = None) -> bytes:
    """The bytes of one zip member, its size checked first (``check_member_size``)."""
    info = check_member_size(zf, path, name, limit)
    try:
        return zf.read(info)
    except ZIP_ERRORS as err:
        raise DataError(f"{path}: member '{name}' is truncated or corrupt ({err})") from None


def read_weights(zf: zipfile.ZipFile, path: str | os.PathLike, name: str) -> dict:
    """A torch state dict from a zip member, loaded with ``weights_only=True`` (no code runs)."""
    import pickle

    import torch

    data = read_member(zf, path, name)
    try:
        state = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, KeyError, IndexError, TypeError, AttributeError, *ZIP_ERRORS) as err:
        reason = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise DataError(f"{path}: member '{name}' is not a plain state dict of tensors ({reason})") from None
    if not isinstance(state, dict) or not all(isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state.items()):
        raise DataError(f"{path}: member '{name}' is not a state dict (names to tensors)")
    return state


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
