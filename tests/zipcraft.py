"""Crafting hostile bundle files for the loader tests: members, re-signing, raw zips, bombs."""

from __future__ import annotations

import hashlib
import io
import json
import struct
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np


def members(path: Path) -> dict[str, bytes]:
    """Every member of a zip, by name, in order."""
    with zipfile.ZipFile(path) as zf:
        return {n: zf.read(n) for n in zf.namelist()}


def write_members(path: Path, items: dict[str, bytes]) -> Path:
    """A plain stored zip of ``items`` (what a re-zipping tool would write)."""
    with zipfile.ZipFile(path, "w") as zf:
        for n, b in items.items():
            zf.writestr(n, b)
    return path


def zip_bytes(items: dict[str, bytes]) -> bytes:
    """:func:`write_members` into memory."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for n, b in items.items():
            zf.writestr(n, b)
    return buf.getvalue()


def npy(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, a, allow_pickle=False)
    return buf.getvalue()


def npy_raw(descr: str, shape: tuple[int, ...], payload: bytes) -> bytes:
    """A ``.npy`` with any header at all (object, structured, lying shapes): NumPy's layout."""
    header = f"{{'descr': {descr!r}, 'fortran_order': False, 'shape': {shape!r}, }}"
    pad = 64 - (10 + len(header) + 1) % 64
    text = (header + " " * pad + "\n").encode("latin1")
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(text)) + text + payload


def manifest(items: dict[str, bytes]) -> dict:
    return json.loads(items["manifest.json"])


def resign(items: dict[str, bytes], name: str, blob: bytes | None) -> dict[str, bytes]:
    """``items`` with array ``name`` replaced by ``blob`` (None: removed) and the manifest's
    SHA-256 recomputed, as an attacker would."""
    items = dict(items)
    man = manifest(items)
    if blob is None:
        items.pop(f"{name}.npy", None)
        man["arrays"].pop(name, None)
    else:
        items[f"{name}.npy"] = blob
        man["arrays"][name] = hashlib.sha256(blob).hexdigest()
    items["manifest.json"] = json.dumps(man, sort_keys=True).encode()
    return items


@dataclass(frozen=True)
class RawMember:
    """One zip member as written byte for byte: ``payload`` as stored, sizes as declared."""

    name: str
    payload: bytes
    size: int  # declared inflated size
    crc: int
    method: int = zipfile.ZIP_STORED

    @classmethod
    def stored(cls, name: str, data: bytes) -> RawMember:
        return cls(name, data, len(data), zlib.crc32(data))


def raw_zip(entries: list[RawMember], alias: dict[int, int] | None = None) -> bytes:
    """A zip whose directory says exactly what ``entries`` declare (no zipfile checks).

    ``alias`` ``{i: j}``: entry i's directory record points at entry j's bytes (overlap).
    """
    out, offsets = bytearray(), []
    for e in entries:
        offsets.append(len(out))
        name = e.name.encode()
        out += struct.pack(
            "<IHHHHHIIIHH", 0x04034B50, 20, 0, e.method, 0, 0x21, e.crc, len(e.payload), e.size,
            len(name), 0,
        )  # fmt: skip
        out += name + e.payload
    central = bytearray()
    for i, e in enumerate(entries):
        offset = offsets[(alias or {}).get(i, i)]
        central += struct.pack(
            "<IHHHHHHIIIHHHHHII", 0x02014B50, 20, 20, 0, e.method, 0, 0x21, e.crc,
            len(e.payload), e.size, len(e.name.encode()), 0, 0, 0, 0, 0, offset,
        )  # fmt: skip
        central += e.name.encode()
    start = len(out)
    out += central
    out += struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, len(entries), len(entries), len(central),
                       start, 0)  # fmt: skip
    return bytes(out)


def zero_bomb(size: int, head: bytes = b"") -> tuple[bytes, int, str]:
    """Raw deflate of ``head`` + zeros up to ``size`` bytes, its CRC-32 and SHA-256.

    Built in well under a second for a GiB: full-flush blocks of 16 MiB of zeros deflate to
    the same bytes every time, so one block is compressed and repeated.
    """
    block = 16 << 20
    assert size % block == 0 and len(head) < block
    c = zlib.compressobj(9, zlib.DEFLATED, -15)
    first = bytearray(block)
    first[: len(head)] = head
    a = c.compress(bytes(first)) + c.flush(zlib.Z_FULL_FLUSH)
    b = c.compress(bytes(block)) + c.flush(zlib.Z_FULL_FLUSH)
    payload = a + b * (size // block - 2) + c.compress(bytes(block)) + c.flush()
    crc, sha = zlib.crc32(bytes(first)), hashlib.sha256(bytes(first))
    zeros = bytes(block)
    for _ in range(size // block - 1):
        crc = zlib.crc32(zeros, crc)
        sha.update(zeros)
    return payload, crc, sha.hexdigest()
