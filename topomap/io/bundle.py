"""Versioned array bundles: one zip holding ``manifest.json`` and plain ``.npy`` arrays.

Maps and vocabularies are stored this way: data, not code (no pickle), written atomically
by :mod:`topomap.io.outputs` (temp file + rename, so a crash never leaves half a file), and
read by a loader that trusts nothing in the file.

What protects what
------------------
* **Digests catch accidents.** The manifest is covered by its zip CRC-32, and it holds the
  SHA-256 of every array, checked against the bytes read (a deflated member's CRC-32 is
  checked too). A flipped bit, a truncated copy or an array taken from another file gives
  a clear error. These digests are not keyed: whoever edits a file can recompute them, so
  they prove nothing about a file made to deceive.
* **Limits and checks make crafted files harmless.** Before anything is inflated, the
  loader checks the zip's directory (member names, count, duplicates, overlaps, compression
  method, encryption) and the declared sizes against :class:`BundleLimits` (per member, in
  total, compression ratio); before any array's data is read, every ``.npy`` header (dtype
  allowed, C order, a shape whose bytes are exactly what the member declares). It then
  streams each member into
  its preallocated array, never reading past what was declared. Only arrays named in the
  manifest are read; any other member is refused. The kind's own loader (e.g.
  :func:`topomap.io.mapfile.load_map`) then checks every array's shape, dtype and values
  against the others, through the ``check`` hook before reading and after it, before any
  library sees them.

Every failure is a :class:`~topomap.errors.MapFileError` naming the file and the problem.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import re
import struct
import warnings
import zipfile
import zlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, TypeAlias

import numpy as np

from topomap.errors import MapFileError
from topomap.io.outputs import write_output

__all__ = [
    "ArrayHeader",
    "BundleLimits",
    "check_array_dtype",
    "clip",
    "load_bundle",
    "save_bundle",
]

_MANIFEST = "manifest.json"
_MANIFEST_KEYS = {"kind", "version", "meta", "arrays"}
# array names: what the writers use (``sigstate_vocabulary/centres_1``), nothing a shell or a
# path could misread
_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.\-]*(/[A-Za-z0-9_][A-Za-z0-9_.\-]*)*")
_MAX_NAME = 200
_DIGEST = re.compile(r"[0-9a-f]{64}")
_CHUNK = 4 << 20  # bytes per streamed read: bounded copies, few calls
_LOCAL_HEADER = 30  # fixed part of a zip local file header
# a JSON string (an unterminated one runs to the end, so the scan stays linear)
_JSON_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"?', re.DOTALL)
_JSON_NON_BRACKETS = bytes(b for b in range(256) if b not in b"[]{}")


@dataclass(frozen=True)
class BundleLimits:
    """What a bundle may claim before any of it is inflated.

    Sizes are checked twice: on the zip directory's declared sizes before reading, and on
    the bytes as they stream (a member never yields more than it declared, and one that
    yields less is truncated). Every ``.npy`` member must also hold exactly the bytes its
    header's shape and dtype need, so the per-member limit is tied to the declared shapes.

    Attributes
    ----------
    max_total_bytes : int
        All members together, inflated (default 4 GiB).
    max_member_bytes : int or None
        One member, inflated; None: ``max_total_bytes``.
    max_manifest_bytes : int
        ``manifest.json`` (default 16 MiB: the names of ~300k frames).
    max_members : int
        Members in the zip.
    max_ratio : float
        Largest inflated / compressed size of a deflated member bigger than
        ``ratio_exempt_bytes`` (the writer stores members uncompressed; zeros deflate about
        1000:1, real arrays rarely beyond 10:1).
    ratio_exempt_bytes : int
        Members up to this inflated size skip the ratio check (small arrays of zeros are
        normal).
    max_json_depth : int
        Nesting of lists and objects in the manifest.
    max_header_bytes : int
        One ``.npy`` header (NumPy's own safety limit).
    max_ndim : int
        Dimensions of one array.

    Examples
    --------
    >>> BundleLimits().max_total_bytes == 4 << 30
    True
    >>> BundleLimits(max_total_bytes=1 << 20).member_limit
    1048576
    """

    max_total_bytes: int = 4 << 30
    max_member_bytes: int | None = None
    max_manifest_bytes: int = 16 << 20
    max_members: int = 10_000
    max_ratio: float = 200.0
    ratio_exempt_bytes: int = 16 << 20
    max_json_depth: int = 64
    max_header_bytes: int = 10_000
    max_ndim: int = 32

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if v is None and f.name == "max_member_bytes":
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
                raise ValueError(f"BundleLimits.{f.name} must be a positive number, got {v!r}")

    @property
    def member_limit(self) -> int:
        """The inflated size one member may have."""
        if self.max_member_bytes is None:
            return int(self.max_total_bytes)
        return int(min(self.max_member_bytes, self.max_total_bytes))


@dataclass(frozen=True)
class ArrayHeader:
    """Shape and dtype of a stored array, from its ``.npy`` header, before its data is read.

    Has the ``shape``, ``dtype`` and ``ndim`` of an array, so shape checks written for
    arrays run unchanged on headers.

    Examples
    --------
    >>> h = ArrayHeader((3, 4), np.dtype(np.float32))
    >>> h.ndim, h.size, h.nbytes
    (2, 12, 48)
    """

    shape: tuple[int, ...]
    dtype: np.dtype

    @property
    def ndim(self) -> int:
        return len(self.shape)

    @property
    def size(self) -> int:
        return math.prod(self.shape)

    @property
    def nbytes(self) -> int:
        return self.size * self.dtype.itemsize


def check_array_dtype(dtype: np.dtype) -> str | None:
    """Why ``dtype`` cannot be stored in a bundle, or None when it can.

    Bundles hold plain numbers only: bool, signed and unsigned integers of 1-8 bytes and
    floats of 2-8 bytes. Objects (pickle), strings, complex, structured and sub-array dtypes,
    dates and ``longdouble`` are refused.

    Examples
    --------
    >>> check_array_dtype(np.dtype("<i8")) is None
    True
    >>> check_array_dtype(np.dtype(complex))
    'dtype complex128 is not allowed (plain bool, integer or float only)'
    """
    dt = np.dtype(dtype)
    ok = (
        dt.fields is None
        and dt.subdtype is None
        and dt.kind in "biuf"
        and dt.itemsize <= 8
        and not (dt.kind == "f" and dt.itemsize < 2)
    )
    return None if ok else f"dtype {dt} is not allowed (plain bool, integer or float only)"


def _array_bytes(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(a), allow_pickle=False)
    return buf.getvalue()


def save_bundle(
    path: str | Path,
    *,
    kind: str,
    version: int,
    meta: dict[str, Any],
    arrays: dict[str, np.ndarray],
    private: bool = False,
) -> None:
    """Save ``meta`` (JSON-serialisable) and ``arrays`` as one bundle file.

    Only what :func:`load_bundle` accepts can be written: array names of letters, digits,
    ``_ . -`` and ``/`` between parts, and the dtypes of :func:`check_array_dtype`. The file
    is written by :func:`topomap.io.outputs.open_output` (atomically, through a symbolic
    link, directly to a FIFO or device); ``private`` files (cache entries) are always
    replaced by a regular file.

    Examples
    --------
    >>> import tempfile, numpy as np
    >>> p = Path(tempfile.mkdtemp()) / "x.bundle"
    >>> save_bundle(p, kind="demo", version=1, meta={"a": 1}, arrays={"v": np.arange(3)})
    >>> meta, arrays = load_bundle(p, kind="demo", version=1)
    >>> meta["a"], arrays["v"].tolist()
    (1, [0, 1, 2])
    """
    for name, a in arrays.items():
        dtype = np.asarray(a).dtype
        if dtype.kind == "O":
            raise TypeError(f"array {name!r}: object arrays cannot be stored (they need pickle)")
        problem = check_array_dtype(dtype)
        if problem is not None:
            raise TypeError(f"array {name!r}: {problem}")
        if not _NAME.fullmatch(name) or len(name) > _MAX_NAME:
            raise ValueError(f"array name {name!r} cannot be stored")
    blobs = {name: _array_bytes(np.asarray(a)) for name, a in arrays.items()}
    manifest = {
        "kind": kind,
        "version": version,
        "meta": meta,
        "arrays": {name: hashlib.sha256(b).hexdigest() for name, b in blobs.items()},
    }
    buf = io.BytesIO()
    # fixed timestamps and sorted names: same content -> same bytes (bit-for-bit reproducible maps)
    # stored, not deflated: loading is then a memcpy (a vocabulary's near-random centre bits
    # compress by only ~20% and inflating them was 3/4 of its load time)
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED) as zf:
        for name, data in [(_MANIFEST, json.dumps(manifest, sort_keys=True).encode())] + [
            (f"{n}.npy", blobs[n]) for n in sorted(blobs)
        ]:
            info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_STORED
            zf.writestr(info, data)
    write_output(path, buf.getvalue(), private=private)


def load_bundle(
    path: str | Path,
    *,
    kind: str,
    version: int,
    limits: BundleLimits | None = None,
    check: Callable[[dict[str, Any], Mapping[str, ArrayHeader]], None] | None = None,
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Load a bundle saved by :func:`save_bundle`, trusting nothing in it.

    Parameters
    ----------
    path : str or Path
    kind, version : str, int
        What the manifest must say.
    limits : BundleLimits, optional
        Size limits (default :class:`BundleLimits`).
    check : callable, optional
        ``check(meta, headers)`` runs once every array's header is read and before any
        array's data is: the kind's own shape and dtype rules (it raises
        :class:`~topomap.errors.MapFileError` to refuse the file).

    Returns
    -------
    meta : dict
    arrays : dict of str -> ndarray
        C-ordered, native byte order, dtypes as in :func:`check_array_dtype`.

    Raises
    ------
    MapFileError
        Missing, truncated, altered, oversized or malformed file, with one line naming the
        file and the problem (the module docstring lists the checks).

    Examples
    --------
    >>> import tempfile, numpy as np
    >>> p = Path(tempfile.mkdtemp()) / "x.bundle"
    >>> save_bundle(p, kind="demo", version=1, meta={}, arrays={"v": np.zeros(1000)})
    >>> try:
    ...     load_bundle(p, kind="demo", version=1, limits=BundleLimits(max_total_bytes=4000))
    ... except MapFileError as e:
    ...     print(e.problem)
    member 'v.npy' declares 8128 bytes, over the limit of 4000
    """
    path = Path(path)
    limits = BundleLimits() if limits is None else limits
    if path.is_dir():
        raise MapFileError(path, f"is a folder, not a {kind} file")
    if not path.is_file():
        raise MapFileError(path, "no such file")
    try:
        with open(path, "rb") as raw, zipfile.ZipFile(raw) as zf:
            return _Reader(path, zf, raw, kind, limits).load(version, check)
    except MapFileError:
        raise
    except (
        zipfile.BadZipFile,
        zlib.error,
        NotImplementedError,
        RuntimeError,
        OSError,
        EOFError,
        ValueError,
        KeyError,
        TypeError,
        OverflowError,
        struct.error,
    ) as exc:
        raise MapFileError(path, f"unreadable or truncated {kind} file ({clip(exc)})") from None


def clip(x: object, n: int = 120) -> str:
    """``x`` for a one-line message: repr-escaped when a string, and at most ``n`` characters."""
    s = repr(x) if isinstance(x, str) else str(x)
    s = " ".join(s.split())
    return s if len(s) <= n else s[: n - 1] + "…"


# an array member's bytes: zipfile's stream, or a stored member read in place (_Window)
_MemberStream: TypeAlias = io.BufferedIOBase | io.RawIOBase


class _Reader:
    """One pass over a bundle's zip: directory checks, manifest, headers, then data."""

    def __init__(
        self,
        path: Path,
        zf: zipfile.ZipFile,
        raw: io.BufferedReader,
        kind: str,
        limits: BundleLimits,
    ):
        self.path = path
        self.zf = zf
        self.raw = raw
        self.kind = kind
        self.limits = limits

    def fail(self, problem: str) -> MapFileError:
        return MapFileError(self.path, problem)

    # -- the zip directory ----------------------------------------------------------------

    def directory(self) -> dict[str, zipfile.ZipInfo]:
        infos = self.zf.infolist()
        if len(infos) > self.limits.max_members:
            raise self.fail(f"{len(infos)} members, over the limit of {self.limits.max_members}")
        members: dict[str, zipfile.ZipInfo] = {}
        for info in infos:
            name = info.filename
            if name in members:
                raise self.fail(f"member {clip(name)} appears twice")
            if name != _MANIFEST and not name.endswith(".npy"):
                raise self.fail(f"unexpected member {clip(name)} (not part of the format)")
            members[name] = info
        # members may not share bytes (overlapping entries inflate one payload many times)
        spans = sorted(infos, key=lambda i: i.header_offset)
        end_of_data = getattr(self.zf, "start_dir", None)
        for info, nxt in zip(spans, [*spans[1:], None], strict=True):
            limit = end_of_data if nxt is None else nxt.header_offset
            if (
                limit is not None
                and info.header_offset + _LOCAL_HEADER + info.compress_size > limit
            ):
                raise self.fail(f"member {clip(info.filename)} overlaps the next one")
        return members

    def check_member(self, info: zipfile.ZipInfo, limit: int) -> None:
        """Refuse a member from its declared sizes, before inflating any of it."""
        what = f"member {clip(info.filename)}"
        if info.flag_bits & 0x1:
            raise self.fail(f"{what} is encrypted")
        if info.compress_type == zipfile.ZIP_STORED:
            if info.compress_size != info.file_size:
                raise self.fail(f"{what} is stored with two different sizes")
        elif info.compress_type == zipfile.ZIP_DEFLATED:
            big = info.file_size > self.limits.ratio_exempt_bytes
            if big and info.file_size > self.limits.max_ratio * max(info.compress_size, 1):
                raise self.fail(
                    f"{what} inflates {info.compress_size} bytes to {info.file_size} "
                    f"(ratio over {self.limits.max_ratio:g}: a zip bomb?)"
                )
        else:
            raise self.fail(
                f"{what} uses compression method {info.compress_type} (stored or deflated only)"
            )
        if info.file_size > limit:
            raise self.fail(f"{what} declares {info.file_size} bytes, over the limit of {limit}")

    # -- the manifest ---------------------------------------------------------------------

    def read_small(self, info: zipfile.ZipInfo, limit: int) -> bytes:
        """A whole small member, never more than ``limit`` bytes whatever it declared."""
        with self.zf.open(info) as f:
            data = f.read(limit + 1)
            if len(data) > limit:
                raise self.fail(f"member {clip(info.filename)} is over {limit} bytes")
            if len(data) != info.file_size:
                raise self.fail(f"member {clip(info.filename)} is truncated")
            f.read(1)  # at the end: the CRC-32 is checked
        return data

    def manifest(self, members: dict[str, zipfile.ZipInfo], version: int) -> dict[str, Any]:
        info = members.get(_MANIFEST)
        if info is None:
            raise self.fail(f"not a topomap {self.kind} file (no manifest)")
        self.check_member(info, self.limits.max_manifest_bytes)
        text = self.read_small(info, self.limits.max_manifest_bytes)
        depth = _json_depth(text)
        if depth > self.limits.max_json_depth:
            raise self.fail(
                f"manifest nested {depth} levels deep (limit {self.limits.max_json_depth})"
            )
        try:
            manifest = json.loads(text, object_pairs_hook=_unique_keys)
        except RecursionError:
            raise self.fail("manifest nested too deeply") from None
        except (ValueError, UnicodeDecodeError) as exc:  # JSONDecodeError is a ValueError
            raise self.fail(f"manifest is not valid JSON ({clip(exc)})") from None
        if not isinstance(manifest, dict) or manifest.get("kind") != self.kind:
            found = manifest.get("kind") if isinstance(manifest, dict) else None
            raise self.fail(f"not a topomap {self.kind} file (kind {clip(found)})")
        if manifest.get("version") != version:
            raise self.fail(
                f"{self.kind} file version {clip(manifest.get('version'))}; "
                f"this topomap reads version {version}"
            )
        extra = set(manifest) - _MANIFEST_KEYS
        if extra:
            raise self.fail(f"unknown manifest entries {clip(sorted(extra))}")
        if not isinstance(manifest.get("meta"), dict):
            raise self.fail("manifest has no meta object")
        arrays = manifest.get("arrays")
        if not isinstance(arrays, dict):
            raise self.fail("manifest has no arrays object")
        for name, digest in arrays.items():
            if not _NAME.fullmatch(name) or len(name) > _MAX_NAME:
                raise self.fail(f"array name {clip(name)} is not allowed")
            if not isinstance(digest, str) or not _DIGEST.fullmatch(digest):
                raise self.fail(f"array {clip(name)} has no valid SHA-256 in the manifest")
        return manifest

    # -- the arrays -----------------------------------------------------------------------

    def header(self, info: zipfile.ZipInfo) -> tuple[ArrayHeader, int]:
        """The member's array header and the header's length in bytes."""
        what = f"array member {clip(info.filename)}"
        with self.open_array(info) as f:
            magic = _read_exactly(f, 10)
            if len(magic) < 10 or magic[:6] != b"\x93NUMPY":
                raise self.fail(f"{what} is not a .npy array")
            major, minor = magic[6], magic[7]
            if minor != 0:
                raise self.fail(f"{what} has .npy format version {major}.{minor}")
            if major == 1:
                length = magic[8:10]
                hlen = struct.unpack("<H", length)[0]
                read_header = np.lib.format.read_array_header_1_0
            elif major == 2:
                length = magic[8:10] + _read_exactly(f, 2)
                hlen = struct.unpack("<I", length)[0] if len(length) == 4 else 0
                read_header = np.lib.format.read_array_header_2_0
            else:
                raise self.fail(f"{what} has .npy format version {major} (1 or 2 only)")
            if hlen > self.limits.max_header_bytes:
                raise self.fail(
                    f"{what} has a {hlen}-byte header (limit {self.limits.max_header_bytes})"
                )
            text = _read_exactly(f, hlen)
        if len(length) < (2 if major == 1 else 4) or len(text) < hlen:
            raise self.fail(f"{what} is truncated")
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # NumPy warns about Python 2 headers
                shape, fortran, dtype = read_header(
                    io.BytesIO(length + text), max_header_size=self.limits.max_header_bytes
                )
        except Exception:  # NumPy's parser raises many kinds (its Python 2 fallback tokenizes)
            raise self.fail(f"{what} has an unreadable .npy header") from None
        start = 8 + len(length)
        problem = check_array_dtype(dtype)
        if problem is not None:
            raise self.fail(f"{what}: {problem}")
        if fortran:
            raise self.fail(f"{what} is in Fortran order (C order only)")
        if len(shape) > self.limits.max_ndim or any(not 0 <= s < 1 << 62 for s in shape):
            raise self.fail(f"{what} has shape {clip(shape)}")
        h = ArrayHeader(tuple(int(s) for s in shape), dtype)
        hbytes = start + hlen
        if hbytes + h.nbytes != info.file_size:
            raise self.fail(
                f"{what} declares {dtype} {h.shape} ({h.nbytes} bytes) but holds "
                f"{info.file_size - hbytes} bytes of data"
            )
        return h, hbytes

    def open_array(self, info: zipfile.ZipInfo) -> _MemberStream:
        """A stream of the member's inflated bytes, never longer than it declared.

        Stored members (what the writer makes) are read straight from the file into the
        array, without zipfile's copies and CRC-32: their SHA-256 covers every byte.
        """
        if info.compress_type != zipfile.ZIP_STORED:
            # a ZipExtFile (a BufferedIOBase); typeshed types ZipFile.open as IO[bytes]
            return self.zf.open(info)  # type: ignore[return-value]
        self.raw.seek(info.header_offset)
        head = self.raw.read(_LOCAL_HEADER)
        if len(head) < _LOCAL_HEADER or head[:4] != b"PK\x03\x04":
            raise self.fail(f"member {clip(info.filename)} has no local header")
        name_len, extra_len = struct.unpack("<HH", head[26:30])
        name = self.raw.read(name_len)
        if name != info.orig_filename.encode("utf-8" if info.flag_bits & 0x800 else "cp437"):
            raise self.fail(f"member {clip(info.filename)} is named differently in its header")
        start = info.header_offset + _LOCAL_HEADER + name_len + extra_len
        return _Window(self.raw, start, info.file_size)

    def data(self, info: zipfile.ZipInfo, h: ArrayHeader, hbytes: int, digest: str) -> np.ndarray:
        """The member streamed into a fresh array, its SHA-256 checked."""
        name = info.filename[: -len(".npy")]
        sha = hashlib.sha256()
        out = np.empty(h.shape, h.dtype)
        # (NumPy's stubs declare ndarray's buffer protocol only from Python 3.12 on)
        view = memoryview(out.reshape(-1).view(np.uint8)) if out.size else memoryview(b"")  # type: ignore[arg-type]
        with self.open_array(info) as f:
            head = _read_exactly(f, hbytes)
            sha.update(head)
            pos = 0
            while pos < len(view):
                got = f.readinto(view[pos : pos + _CHUNK])
                if not got:
                    raise self.fail(f"array {clip(name)} is truncated")
                sha.update(view[pos : pos + got])
                pos += got
            if len(head) < hbytes or f.read(1):  # a deflated member's CRC-32 is checked here
                raise self.fail(f"array {clip(name)} does not match its declared size")
        if sha.hexdigest() != digest:
            raise self.fail(f"array {clip(name)} fails its checksum (file altered?)")
        if not out.dtype.isnative:
            out = out.astype(out.dtype.newbyteorder("="))
        return out

    def load(
        self,
        version: int,
        check: Callable[[dict[str, Any], Mapping[str, ArrayHeader]], None] | None,
    ) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        members = self.directory()
        manifest = self.manifest(members, version)
        digests: dict[str, str] = manifest["arrays"]
        wanted = {f"{n}.npy": n for n in digests}
        for member in members:
            if member != _MANIFEST and member not in wanted:
                raise self.fail(f"unexpected member {clip(member)} (not in the manifest)")
        total = members[_MANIFEST].file_size
        for member, name in wanted.items():
            info = members.get(member)
            if info is None:
                raise self.fail(f"array {clip(name)} is missing")
            self.check_member(info, self.limits.member_limit)
            total += info.file_size
        if total > self.limits.max_total_bytes:
            raise self.fail(
                f"members add up to {total} bytes, over the limit of {self.limits.max_total_bytes}"
            )
        # headers first (a few bytes each): the kind's checks see every shape before any
        # array is allocated
        order = sorted(wanted, key=lambda m: members[m].header_offset)
        headers = {wanted[m]: self.header(members[m]) for m in order}
        if check is not None:
            check(manifest["meta"], {n: h for n, (h, _) in headers.items()})
        arrays = {}
        for m in order:
            name = wanted[m]
            h, hbytes = headers[name]
            arrays[name] = self.data(members[m], h, hbytes, digests[name])
        return manifest["meta"], {n: arrays[n] for n in digests}


class _Window(io.RawIOBase):
    """``size`` bytes of ``fp`` from ``start``: a stored member, read in place."""

    def __init__(self, fp: io.BufferedReader, start: int, size: int) -> None:
        self.fp, self.pos, self.left = fp, start, size

    def readable(self) -> bool:
        return True

    def readinto(self, b: Any) -> int:
        n = min(len(b), self.left)
        if n <= 0:
            return 0
        self.fp.seek(self.pos)
        got = self.fp.readinto(memoryview(b)[:n]) or 0
        self.pos += got
        self.left -= got
        return got


def _read_exactly(f: _MemberStream, n: int) -> bytes:
    """Up to ``n`` bytes (fewer only at the end of the member)."""
    parts, got = [], 0
    while got < n:
        b = f.read(n - got)
        if not b:
            break
        parts.append(b)
        got += len(b)
    return b"".join(parts)


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise ValueError(f"duplicate key {k!r}")
        out[k] = v
    return out


def _json_depth(text: bytes) -> int:
    """Deepest nesting of lists and objects in JSON ``text``, in linear time and no recursion.

    Strings are dropped first (brackets inside them do not count), then the brackets left are
    summed as +1 / -1 steps.

    Examples
    --------
    >>> _json_depth(b'{"a": [[1], "]]]"], "b": {}}')
    3
    """
    skeleton = _JSON_STRING.sub(b"", text).translate(None, delete=_JSON_NON_BRACKETS)
    if not skeleton:
        return 0
    b = np.frombuffer(skeleton, np.uint8)
    step = np.where((b == ord("[")) | (b == ord("{")), 1, -1).astype(np.int32)
    return int(np.cumsum(step, dtype=np.int32).max())
