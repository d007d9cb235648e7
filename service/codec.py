"""Binary values for the store: a small versioned header, raw array bytes, JSON metadata.

Layout (little-endian)::

    magic b"DWND" | u16 format version | u16 kind | u32 meta length | u32 array count
    then per array: u8 dtype code | u8 ndim | ndim * u32 dims | u64 byte length
    then the JSON metadata, then each array's raw bytes, in order,
    and last a u32 CRC-32 of everything before it (catches a flipped byte).

Never pickle: a value from Redis is untrusted bytes.  Anything that does not
parse exactly raises :class:`CorruptValue`, which the store treats as a miss.
"""

from __future__ import annotations

import json
import struct
import zlib
from collections.abc import Sequence
from typing import Any

import numpy as np

MAGIC = b"DWND"
VERSION = 1
KIND_TERRAIN = 1
KIND_PLAN = 2
KIND_WIND = 3

_HEAD = struct.Struct("<4sHHII")
_DTYPES: dict[int, np.dtype] = {1: np.dtype("<f8"), 2: np.dtype("u1"), 3: np.dtype("<i8")}
_CODES = {dt: code for code, dt in _DTYPES.items()}
_MAX_NDIM = 4


class CorruptValue(ValueError):
    """A stored value that does not parse (truncated, foreign or of another version)."""


def encode(kind: int, meta: dict[str, Any], arrays: Sequence[np.ndarray] = ()) -> bytes:
    """Pack ``meta`` (JSON-able) and ``arrays`` (float64, uint8 or int64) into bytes."""
    meta_bytes = json.dumps(meta, separators=(",", ":"), allow_nan=False).encode()
    parts = [_HEAD.pack(MAGIC, VERSION, kind, len(meta_bytes), len(arrays))]
    blobs = []
    for a in arrays:
        dt = np.dtype(a.dtype).newbyteorder("<") if a.dtype.byteorder not in "|" else a.dtype
        code = _CODES[dt]
        a = np.ascontiguousarray(a, dtype=dt)
        parts.append(
            struct.pack("<BB", code, a.ndim)
            + struct.pack(f"<{a.ndim}I", *a.shape)
            + struct.pack("<Q", a.nbytes)
        )
        blobs.append(a.tobytes())
    parts.append(meta_bytes)
    parts.extend(blobs)
    body = b"".join(parts)
    return body + struct.pack("<I", zlib.crc32(body))


def decode(data: bytes, kind: int) -> tuple[dict[str, Any], list[np.ndarray]]:
    """Inverse of :func:`encode`; raises :class:`CorruptValue` for anything malformed."""
    view = memoryview(data)
    try:
        if len(view) < _HEAD.size + 4:
            raise CorruptValue(f"value of {len(view)} bytes is shorter than the header")
        (crc,) = struct.unpack_from("<I", view, len(view) - 4)
        view = view[:-4]
        if zlib.crc32(view) != crc:
            raise CorruptValue("checksum mismatch")
        magic, version, got_kind, meta_len, count = _HEAD.unpack_from(view, 0)
        if magic != MAGIC or version != VERSION or got_kind != kind or count > 16:
            raise CorruptValue(f"bad header (magic {magic!r}, version {version}, kind {got_kind})")
        pos = _HEAD.size
        specs = []
        for _ in range(count):
            code, ndim = struct.unpack_from("<BB", view, pos)
            pos += 2
            if code not in _DTYPES or ndim > _MAX_NDIM:
                raise CorruptValue(f"bad array spec (dtype {code}, ndim {ndim})")
            dims = struct.unpack_from(f"<{ndim}I", view, pos)
            pos += 4 * ndim
            (nbytes,) = struct.unpack_from("<Q", view, pos)
            pos += 8
            dt = _DTYPES[code]
            if int(np.prod(dims, dtype=np.int64)) * dt.itemsize != nbytes:
                raise CorruptValue("array length does not match its shape")
            specs.append((dt, dims, nbytes))
        meta = json.loads(bytes(view[pos : pos + meta_len]))
        if not isinstance(meta, dict):
            raise CorruptValue("metadata is not an object")
        pos += meta_len
        arrays = []
        for dt, dims, nbytes in specs:
            if pos + nbytes > len(view):
                raise CorruptValue("truncated array data")
            arrays.append(np.frombuffer(view[pos : pos + nbytes], dtype=dt).reshape(dims))
            pos += nbytes
        if pos != len(view):
            raise CorruptValue(f"{len(view) - pos} trailing bytes")
        return meta, arrays
    except CorruptValue:
        raise
    except (struct.error, ValueError, UnicodeDecodeError) as exc:  # json errors are ValueErrors
        raise CorruptValue(str(exc)) from exc
