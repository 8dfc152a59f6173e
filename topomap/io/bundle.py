"""Versioned array bundles: one zip holding ``manifest.json`` and plain ``.npy`` arrays.

Maps and vocabularies are stored this way: data, not code (no pickle), checked on load
(format name, version, SHA-256 of every array) and written atomically (temp file + rename),
so a crash never leaves half a file and a tampered file gives a clear error.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import tempfile
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from topomap.errors import MapFileError

_MANIFEST = "manifest.json"


def _array_bytes(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(a), allow_pickle=False)
    return buf.getvalue()


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def save_bundle(
    path: str | Path,
    *,
    kind: str,
    version: int,
    meta: dict[str, Any],
    arrays: dict[str, np.ndarray],
) -> None:
    """Save ``meta`` (JSON-serialisable) and ``arrays`` as one bundle file.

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
        if np.asarray(a).dtype == object:
            raise TypeError(f"array {name!r}: object arrays cannot be stored (they need pickle)")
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
    atomic_write_bytes(path, buf.getvalue())


def load_bundle(
    path: str | Path, *, kind: str, version: int
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Load a bundle saved by :func:`save_bundle`, checking kind, version and checksums."""
    path = Path(path)
    if not path.is_file():
        raise MapFileError(path, "no such file")
    try:
        with zipfile.ZipFile(path) as zf:
            try:
                manifest = json.loads(zf.read(_MANIFEST))
            except KeyError:
                raise MapFileError(path, f"not a topomap {kind} file (no manifest)") from None
            if not isinstance(manifest, dict) or manifest.get("kind") != kind:
                found = manifest.get("kind") if isinstance(manifest, dict) else None
                raise MapFileError(path, f"not a topomap {kind} file (kind {found!r})")
            if manifest.get("version") != version:
                raise MapFileError(
                    path,
                    f"{kind} file version {manifest.get('version')!r}; "
                    f"this topomap reads version {version}",
                )
            arrays: dict[str, np.ndarray] = {}
            for name, digest in manifest["arrays"].items():
                try:
                    data = zf.read(f"{name}.npy")
                except KeyError:
                    raise MapFileError(path, f"array {name!r} is missing") from None
                if hashlib.sha256(data).hexdigest() != digest:
                    raise MapFileError(path, f"array {name!r} fails its checksum (file altered?)")
                arrays[name] = np.load(io.BytesIO(data), allow_pickle=False)
    except MapFileError:
        raise
    except (
        zipfile.BadZipFile,
        zlib.error,
        NotImplementedError,
        OSError,
        EOFError,
        ValueError,
        KeyError,
        TypeError,
    ) as exc:
        raise MapFileError(path, f"unreadable or truncated {kind} file ({exc})") from None
    return manifest["meta"], arrays
