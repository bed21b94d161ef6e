"""The policy server's wire format: msgpack maps, numpy arrays as typed byte strings.

An array travels as {"__ndarray__": True, "dtype": "float64", "shape": [14], "data": <bytes>}; only
plain numeric dtypes are accepted (nothing is ever unpickled). Requests carry "cmd" ("hello",
"reset", "act", "bye") and the session token from "hello"; replies carry "ok" and either the result
or "error" (one line that says what was wrong).
"""

from __future__ import annotations

from typing import Any

import msgpack
import numpy as np

from manidp.errors import InvalidInputError

DTYPES = ("float32", "float64", "uint8", "int32", "int64", "bool")
DEFAULT_MAX_MESSAGE_BYTES = 32 * 1024 * 1024
"""The largest request the server takes by default. The largest legitimate one is an observation
with camera frames: four raw 720p frames (1280 x 720 x 3 uint8) are 11 MB, four full-HD frames
25 MB; the joint values and msgpack's framing add a few kB. Configurable (`ServerConfig`,
`manidp serve --max-message-mb`)."""


def _encode(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        if obj.dtype.name not in DTYPES:
            raise InvalidInputError(f"arrays of dtype {obj.dtype} cannot be sent; use one of {DTYPES}")
        return {"__ndarray__": True, "dtype": obj.dtype.name, "shape": list(obj.shape), "data": obj.tobytes()}
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot send a {type(obj).__name__}")


def _decode(obj: dict) -> Any:
    if obj.get("__ndarray__") is not True:
        return obj
    dtype, shape, data = obj.get("dtype"), obj.get("shape"), obj.get("data")
    if dtype not in DTYPES or not isinstance(shape, list) or not isinstance(data, bytes):
        raise InvalidInputError(f"malformed array in the message (dtype {dtype!r}, shape {shape!r})")
    if not all(isinstance(n, int) and n >= 0 for n in shape):
        raise InvalidInputError(f"malformed array shape {shape!r}")
    count = int(np.prod(shape)) if shape else 1
    if count * np.dtype(dtype).itemsize != len(data):
        raise InvalidInputError(
            f"array data holds {len(data)} bytes, shape {shape} of {dtype} needs more or less"
        )
    return np.frombuffer(data, dtype=dtype).reshape(shape).copy()


def pack(message: dict[str, Any]) -> bytes:
    return msgpack.packb(message, default=_encode, use_bin_type=True)


def unpack(raw: bytes, max_bytes: int | None = DEFAULT_MAX_MESSAGE_BYTES) -> dict[str, Any]:
    """A received message; anything but a well-formed map of at most `max_bytes` (None: any size)
    raises InvalidInputError."""
    if max_bytes is not None and len(raw) > max_bytes:
        raise InvalidInputError(f"message of {len(raw)} bytes exceeds the limit of {max_bytes} bytes")
    try:
        message = msgpack.unpackb(raw, object_hook=_decode, raw=False, strict_map_key=True)
    except InvalidInputError:
        raise
    except (ValueError, TypeError, msgpack.ExtraData, msgpack.FormatError, msgpack.StackError) as err:
        raise InvalidInputError(f"the message is not valid msgpack ({err})") from err
    if not isinstance(message, dict):
        raise InvalidInputError(f"a message must be a map, got {type(message).__name__}")
    return message
