"""Zip bombs built cheaply: members whose deflate streams inflate to hundreds of megabytes of one
repeated byte, written without ever holding the inflated bytes.

After ``Z_FULL_FLUSH`` a deflate compressor starts afresh, so a megabyte of one byte compresses
to the same block every time: a member is its header's stream, that block repeated, and a tail.
Its CRC-32 comes from zlib's ``crc32_combine`` arithmetic (ported below), so the zip is valid
and a reader that inflates it all gets the whole of it.
"""

from __future__ import annotations

import io
import json
import struct
import zlib
from pathlib import Path

import numpy as np

_MB = 1 << 20


def _gf2_times(matrix: list[int], vector: int) -> int:
    total, i = 0, 0
    while vector:
        if vector & 1:
            total ^= matrix[i]
        vector >>= 1
        i += 1
    return total


def _gf2_square(matrix: list[int]) -> list[int]:
    return [_gf2_times(matrix, matrix[n]) for n in range(32)]


def crc32_combine(crc1: int, crc2: int, len2: int) -> int:
    """CRC-32 of A + B from those of A and B and B's length (zlib's crc32_combine)."""
    if len2 <= 0:
        return crc1
    odd = [0xEDB88320] + [1 << n for n in range(31)]
    even = _gf2_square(odd)
    odd = _gf2_square(even)
    while True:
        even = _gf2_square(odd)
        if len2 & 1:
            crc1 = _gf2_times(even, crc1)
        len2 >>= 1
        if not len2:
            break
        odd = _gf2_square(even)
        if len2 & 1:
            crc1 = _gf2_times(odd, crc1)
        len2 >>= 1
        if not len2:
            break
    return crc1 ^ crc2


def crc32_repeated(byte: int, n: int) -> int:
    """CRC-32 of ``n`` copies of ``byte``: the rest's, then runs of 2^k megabytes appended by doubling."""
    blocks, rest = divmod(n, _MB)
    crc, unit, size = zlib.crc32(bytes([byte]) * rest), zlib.crc32(bytes([byte]) * _MB), _MB
    while blocks:
        if blocks & 1:
            crc = crc32_combine(crc, unit, size)
        unit, size = crc32_combine(unit, unit, size), size * 2
        blocks >>= 1
    return crc


class Member:
    """A deflated member: ``prefix`` then ``n`` copies of ``byte``."""

    def __init__(self, name: str, prefix: bytes, n: int = 0, byte: int = 0):
        self.name, self.size = name, len(prefix) + n
        c = zlib.compressobj(9, zlib.DEFLATED, -15)
        self.head = c.compress(prefix) + c.flush(zlib.Z_FULL_FLUSH)
        self.repeats, rest = divmod(n, _MB)
        self.block = c.compress(bytes([byte]) * _MB) + c.flush(zlib.Z_FULL_FLUSH) if self.repeats else b""
        if self.repeats > 1:
            assert c.compress(bytes([byte]) * _MB) + c.flush(zlib.Z_FULL_FLUSH) == self.block
        self.tail = c.compress(bytes([byte]) * rest) + c.flush()
        self.compressed = len(self.head) + self.repeats * len(self.block) + len(self.tail)
        self.crc = crc32_combine(zlib.crc32(prefix), crc32_repeated(byte, n), n)

    def write(self, out) -> None:
        out.write(self.head)
        for _ in range(self.repeats):
            out.write(self.block)
        out.write(self.tail)


def write_zip(path: Path, members: list[Member]) -> Path:
    """A zip (no zip64: each size under 4 GiB) of deflated ``members``."""
    central, offsets = b"", []
    with open(path, "wb") as out:
        for m in members:
            assert m.size < 1 << 32 and m.compressed < 1 << 32
            name = m.name.encode()
            offsets.append(out.tell())
            out.write(struct.pack("<IHHHHHIIIHH", 0x04034B50, 20, 0, 8, 0, 0x21, m.crc, m.compressed, m.size, len(name), 0) + name)
            m.write(out)
        start = out.tell()
        for m, offset in zip(members, offsets):
            name = m.name.encode()
            central += struct.pack("<IHHHHHHIIIHHHHHII", 0x02014B50, 20, 20, 0, 8, 0, 0x21, m.crc, m.compressed, m.size,
                                   len(name), 0, 0, 0, 0, 0, offset) + name
        out.write(central)
        out.write(struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, len(members), len(members), len(central), start, 0))
    return path


def _npy(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array, allow_pickle=False)
    return buffer.getvalue()


def _npy_zeros(name: str, shape: tuple[int, ...], dtype) -> Member:
    """A .npy member declaring ``shape`` of ``dtype``, all zeros."""
    buffer = io.BytesIO()
    header = {"descr": np.lib.format.dtype_to_descr(np.dtype(dtype)), "fortran_order": False, "shape": shape}
    np.lib.format.write_array_header_1_0(buffer, header)
    return Member(name, buffer.getvalue(), int(np.prod(shape)) * np.dtype(dtype).itemsize)


def demos_bomb(path: Path, steps: int = 20_000_000, obs_dim: int = 4) -> Path:
    """moma's demonstration format, valid, one trajectory of ``steps`` zero steps: obs (steps + 1,
    obs_dim) float32, acts (steps, 1) float64, rewards (steps,) float64."""
    small = {
        "__moma_format__": np.array("moma-demos"), "format_version": np.array(1),
        "header": np.array(json.dumps({"env_id": "Pendulum-v1", "meta": {}})),
        "obs_lengths": np.array([steps + 1]), "lengths": np.array([steps]), "has_rewards": np.array([True]),
        "terminated": np.array([False]), "truncated": np.array([True]), "meta": np.array(json.dumps([{}])),
    }
    members = [Member(f"{k}.npy", _npy(v)) for k, v in small.items()]
    members += [_npy_zeros("obs.npy", (steps + 1, obs_dim), np.float32), _npy_zeros("acts.npy", (steps, 1), np.float64),
                _npy_zeros("rewards.npy", (steps,), np.float64)]
    return write_zip(path, members)


def inflated_size(path: Path) -> int:
    import zipfile

    with zipfile.ZipFile(path) as zf:
        return sum(i.file_size for i in zf.infolist())


def learner_json_bomb(learner_zip: Path, path: Path, padding: int = 320_000_000) -> Path:
    """``learner_zip`` again, its learner.json followed by ``padding`` spaces (still valid JSON)."""
    import zipfile

    with zipfile.ZipFile(learner_zip) as zf:
        members = {i.filename: zf.read(i) for i in zf.infolist()}
    out = [Member("learner.json", members.pop("learner.json"), padding, ord(" "))]
    out += [Member(name, data) for name, data in members.items()]
    return write_zip(path, out)
