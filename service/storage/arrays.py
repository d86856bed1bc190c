"""numpy arrays and RNG states <-> compact, pickle-free bytes/JSON for the database.

Genomes must round-trip at full float64 precision (rounding to 4 significant figures moved the
torque objective by 30 %), and the PCG64 state holds 128-bit integers, which neither JSON numbers
in every database nor float columns keep exactly. So arrays are stored as a tiny self-describing
binary header plus raw little-endian data, and RNG states as JSON with integers written as strings.
"""

from __future__ import annotations

import json
import struct
from typing import Any

import numpy as np

_MAGIC = b"CGA1"
# one byte per supported dtype: the database never holds object arrays or pickles
_CODES: dict[str, int] = {"<f8": 1, "<i8": 2, "|b1": 3, "<f4": 4, "<i4": 5}
_DTYPES: dict[int, np.dtype] = {v: np.dtype(k) for k, v in _CODES.items()}


class ArrayFormatError(ValueError):
    """Bytes that are not a catgait array blob."""


def pack(array: Any) -> bytes:
    """Serialise an array: magic, dtype code, ndim, uint32 shape, then C-order little-endian data."""
    arr = np.asarray(array)
    if arr.dtype.kind == "f":
        arr = arr.astype("<f4" if arr.dtype.itemsize == 4 else "<f8", copy=False)
    elif arr.dtype.kind in "iu":
        arr = arr.astype("<i8", copy=False)
    code = _CODES.get(arr.dtype.str)
    if code is None:
        raise ArrayFormatError(f"cannot store arrays of dtype {arr.dtype}")
    if arr.ndim > 8:
        raise ArrayFormatError("at most 8 dimensions")
    header = _MAGIC + struct.pack("<BB", code, arr.ndim) + struct.pack(f"<{arr.ndim}I", *arr.shape)
    # joined from the array's own buffer: one copy of the data (a 2407-gene population is 19 MB)
    return b"".join((header, np.ascontiguousarray(arr).data))


def unpack(blob: bytes | memoryview | None) -> np.ndarray | None:
    """Inverse of `pack`; None stays None (a pruned column)."""
    if blob is None:
        return None
    data = bytes(blob)
    if data[:4] != _MAGIC or len(data) < 6:
        raise ArrayFormatError("not a catgait array blob")
    code, ndim = struct.unpack_from("<BB", data, 4)
    shape = struct.unpack_from(f"<{ndim}I", data, 6)
    dtype = _DTYPES.get(code)
    if dtype is None:
        raise ArrayFormatError(f"unknown dtype code {code}")
    offset = 6 + 4 * ndim
    arr = np.frombuffer(data, dtype=dtype, offset=offset).reshape(shape)
    return arr.astype(dtype.newbyteorder("="), copy=True)


def unpack_kept(blob: bytes | memoryview | None) -> np.ndarray:
    """`unpack` of a column retention never prunes (objectives, constraints, ranks, origins)."""
    arr = unpack(blob)
    if arr is None:
        raise ArrayFormatError("an array column that is always kept is empty")
    return arr


MAX_HEADER = 6 + 4 * 8  # magic, dtype code, ndim, up to 8 uint32 dimensions


def parse_header(head: bytes) -> tuple[np.dtype, tuple[int, ...], int]:
    """(dtype, shape, data offset) from the first bytes of a blob (at least `MAX_HEADER`, or all)."""
    if head[:4] != _MAGIC or len(head) < 6:
        raise ArrayFormatError("not a catgait array blob")
    code, ndim = struct.unpack_from("<BB", head, 4)
    dtype = _DTYPES.get(code)
    if dtype is None:
        raise ArrayFormatError(f"unknown dtype code {code}")
    return dtype, tuple(struct.unpack_from(f"<{ndim}I", head, 6)), 6 + 4 * ndim


def _ints_to_str(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _ints_to_str(v) for k, v in value.items()}
    if isinstance(value, bool):
        return value
    if isinstance(value, (int, np.integer)):
        return {"int": str(int(value))}
    return value


def _str_to_ints(value: Any) -> Any:
    if isinstance(value, dict):
        if set(value) == {"int"}:
            return int(value["int"])
        return {k: _str_to_ints(v) for k, v in value.items()}
    return value


def rng_state_to_json(state: dict[str, Any]) -> str:
    """A numpy bit-generator state (e.g. PCG64's 128-bit `state`/`inc`) as exact JSON text."""
    return json.dumps(_ints_to_str(state), sort_keys=True)


def rng_state_from_json(text: str) -> dict[str, Any]:
    state: dict[str, Any] = _str_to_ints(json.loads(text))
    return state
