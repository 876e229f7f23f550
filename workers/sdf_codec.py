"""Bytes of a reachability field for the Redis cache: the core's ``ReachabilitySDF.to_bytes`` / ``from_bytes``.

Never pickle: a cache entry is data another process (or an attacker with Redis access) wrote, so it is parsed,
checked and rebuilt when anything is off (:class:`CorruptField`).
"""

from __future__ import annotations

import hashlib
import json
import struct
from typing import Any

import numpy as np

__all__ = ["encode", "decode", "CorruptField"]


class CorruptField(ValueError):
    """A cache entry that is not a field this code can trust (corrupt, truncated, wrong format version)."""


def encode(sdf: Any) -> bytes:
    """The field as bytes (header + zstd float32 values + mask bits)."""
    to_bytes = getattr(sdf, "to_bytes", None)
    if to_bytes is not None:
        return bytes(to_bytes())
    return _shim_encode(sdf)


def decode(data: bytes, robot: Any = None) -> Any:
    """The field encoded in ``data``; :class:`CorruptField` when it cannot be trusted.

    Args:
        data: bytes from :func:`encode`.
        robot: the robot the field must belong to (checked by the core's ``from_bytes`` when it records one).
    """
    from reachgrasp.reachability.sdf import ReachabilitySDF

    from_bytes = getattr(ReachabilitySDF, "from_bytes", None)
    try:
        if from_bytes is not None:
            return from_bytes(data, robot=robot)
        return _shim_decode(data)
    except CorruptField:
        raise
    except Exception as e:  # noqa: BLE001 - any parse failure means: do not trust it, rebuild
        raise CorruptField(f"cached field unreadable ({type(e).__name__}: {e})") from None


# --- SHIM: delete once ReachabilitySDF.to_bytes/from_bytes (branch sdfsplit) is merged into main -------------
# The same content as the core's format (JSON header with a payload digest, one zstd frame of float32 values and
# packed mask bits); used only when the core has no to_bytes/from_bytes.
_SHIM_MAGIC = b"RGSDFshim1\n"


def _shim_encode(sdf: Any) -> bytes:
    import zstandard

    values = np.ascontiguousarray(sdf.values, dtype=np.float32)
    payload = values.tobytes() + np.packbits(np.asarray(sdf.mask, dtype=bool).ravel()).tobytes()
    header = json.dumps({"grid": sdf.grid.to_dict(), "params": sdf.params.to_dict(),
                         "sha256": hashlib.sha256(payload).hexdigest()}).encode()
    return _SHIM_MAGIC + struct.pack("<I", len(header)) + header + zstandard.ZstdCompressor(level=3).compress(payload)


def _shim_decode(data: bytes) -> Any:
    import zstandard

    from reachgrasp.reachability.grid import GridSpec
    from reachgrasp.reachability.sdf import ReachabilitySDF, SDFParams

    data = bytes(data)
    if not data.startswith(_SHIM_MAGIC):
        raise CorruptField("not a field of this format version")
    off = len(_SHIM_MAGIC)
    (n,) = struct.unpack_from("<I", data, off)
    header = json.loads(data[off + 4:off + 4 + n])
    grid = GridSpec.from_dict(header["grid"])
    n_values = int(np.prod(grid.shape))
    payload = zstandard.ZstdDecompressor().decompress(data[off + 4 + n:], max_output_size=n_values * 4 + n_values)
    if hashlib.sha256(payload).hexdigest() != header["sha256"]:
        raise CorruptField("payload digest mismatch")
    values = np.frombuffer(payload[:n_values * 4], dtype=np.float32).reshape(grid.shape)
    mask = np.unpackbits(np.frombuffer(payload[n_values * 4:], dtype=np.uint8), count=n_values).astype(bool)
    return ReachabilitySDF(values, grid, mask.reshape(grid.shape), SDFParams(**header["params"]), np.float32)
# --- end SHIM ------------------------------------------------------------------------------------------------
