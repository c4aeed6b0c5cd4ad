"""The wire format between the trusted side and a worker.

Requests (trusted -> worker) are pickles: the worker trusts the grader. Answers (worker ->
trusted) are never pickles, since unpickling runs code: encode() writes a JSON tree whose arrays
are .npy blobs after it, and decode() reads them back with allow_pickle=False.
Frames are 8-byte big-endian lengths followed by that many bytes.
"""
from __future__ import annotations

import io
import json
import os
import struct
from pathlib import Path

MAX_FRAME = 1 << 28  # largest message either side accepts (256 MiB)


class CodecError(TypeError):
    pass


def encode(value) -> bytes:
    """value -> bytes: a JSON tree whose arrays are stored as .npy blobs after it."""
    import numpy as np
    blobs = []

    def tree(v, depth=0):
        if depth > 64:
            raise CodecError("the value is nested more than 64 levels deep")
        if v is None or isinstance(v, (bool, str)):
            return v
        if isinstance(v, int):
            return v if abs(v) < 2 ** 63 else {"$int": str(v)}
        if isinstance(v, float):
            return {"$float": repr(v)} if v != v or v in (float("inf"), float("-inf")) else v
        if isinstance(v, bytes):
            blobs.append(np.frombuffer(v, np.uint8))
            return {"$bytes": len(blobs) - 1}
        if isinstance(v, Path):
            return {"$path": str(v)}
        if isinstance(v, (list, tuple)):
            return {"$tuple" if isinstance(v, tuple) else "$list": [tree(x, depth + 1) for x in v]}
        if isinstance(v, dict):
            if not all(isinstance(k, str) for k in v):
                raise CodecError("a returned dict must have str keys")
            return {"$dict": [[k, tree(x, depth + 1)] for k, x in v.items()]}
        if isinstance(v, np.generic):
            v = np.asarray(v)
            blobs.append(v)
            return {"$scalar": len(blobs) - 1}
        if not isinstance(v, np.ndarray) and hasattr(v, "numpy") and callable(v.numpy):
            v = v.numpy()  # a tf.Tensor / tf.Variable
            if not isinstance(v, np.ndarray):
                return tree(v, depth)
        if isinstance(v, np.ndarray):
            if v.dtype == object:
                raise CodecError("an array of Python objects cannot be returned")
            blobs.append(v)
            return {"$array": len(blobs) - 1}
        raise CodecError(f"a value of type {type(v).__name__} cannot be returned from the worker "
                         "(return numbers, strings, numpy arrays, lists or dicts)")

    header = json.dumps(tree(value)).encode()
    out = [struct.pack(">Q", len(header)), header]
    for a in blobs:
        buf = io.BytesIO()
        np.save(buf, a, allow_pickle=False)  # (np.ascontiguousarray would make 0-d arrays 1-d)
        data = buf.getvalue()
        out += [struct.pack(">Q", len(data)), data]
    return b"".join(out)


def decode(data: bytes):
    """bytes from encode() -> value (arrays read with allow_pickle=False: nothing runs)."""
    import numpy as np
    (n,), pos = struct.unpack_from(">Q", data, 0), 8
    header = json.loads(data[pos:pos + n])
    pos += n
    blobs = []
    while pos < len(data):
        (m,) = struct.unpack_from(">Q", data, pos)
        blobs.append(np.load(io.BytesIO(data[pos + 8:pos + 8 + m]), allow_pickle=False))
        pos += 8 + m

    def value(t):
        if not isinstance(t, dict):
            return t
        (tag, v), = t.items()
        if tag == "$list":
            return [value(x) for x in v]
        if tag == "$tuple":
            return tuple(value(x) for x in v)
        if tag == "$dict":
            return {k: value(x) for k, x in v}
        if tag == "$array":
            return blobs[v]
        if tag == "$scalar":
            return blobs[v][()]
        if tag == "$bytes":
            return blobs[v].tobytes()
        if tag == "$int":
            return int(v)
        if tag == "$float":
            return float(v)
        if tag == "$path":
            return Path(v)
        raise CodecError(f"unknown tag {tag!r}")

    return value(header)


def send_frame(fd: int, payload: bytes) -> None:
    data = struct.pack(">Q", len(payload)) + payload
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        view = view[n:]


def read_exact(fd: int, n: int) -> bytes:
    chunks, left = [], n
    while left:
        chunk = os.read(fd, min(left, 1 << 20))
        if not chunk:
            raise EOFError("the other side closed the pipe")
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


def read_frame(fd: int) -> bytes:
    (n,) = struct.unpack(">Q", read_exact(fd, 8))
    if n > MAX_FRAME:
        raise EOFError(f"a message of {n} bytes (more than {MAX_FRAME})")
    return read_exact(fd, n)
