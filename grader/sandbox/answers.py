"""What comes back from a worker, read on the trusted side: the errors the tests see, and an
answer frame split into its record, printed text and payload under the trusted side's own caps
(the worker's caps are the submission's to change)."""
from __future__ import annotations

import builtins
import struct

from grader.sandbox.worker import codec


# What the trusted side takes of an answer, whatever the worker claims: its own caps
# (runtime.PRINT_LIMIT, the error record's cuts) are the submission's to change.
ANSWER_LIMIT = codec.MAX_FRAME   # one answer in all (a value's arrays travel as .npy blobs)


TEXT_LIMIT = 16 << 20            # its JSON parts: a value's structure and strings, an error's record


PRINTED_LIMIT = 1 << 20          # printed text kept per call: the rest is read and dropped


MESSAGE_LIMIT, FRAME_LIMIT, FRAMES, HINT_LIMIT = 20000, 2000, 30, 1000   # an error record's fields


class SubmissionRaised(Exception):
    """An error raised by the submission's code inside the worker (its class is also the builtin
    type that was raised, where that is a builtin: `except NotImplementedError` works)."""

    def __init__(self, record: dict):
        # The record is the worker's: every field checked and cut here.
        self.type_name = _cut(record.get("type"), 100) or "Exception"
        self.message = _cut(record.get("message"), MESSAGE_LIMIT)
        frames = record.get("frames")
        self.frames = [_cut(f, FRAME_LIMIT) for f in frames[-FRAMES:]] if isinstance(frames, list) else []
        self.hint = _cut(record.get("hint"), HINT_LIMIT) or None
        self.import_error = record.get("import_error") is True
        super().__init__(self.message)

    def __str__(self):
        return self.message if self.import_error else f"{self.type_name}: {self.message}"


class WorkerFailed(Exception):
    """The worker was stopped (time budget) or ended (exit, crash, a limit) during a call."""


class Refused(Exception):
    """An answer over the trusted side's caps, or malformed: the call fails, the worker stops."""


def _cut(text, limit: int) -> str:
    text = text if isinstance(text, str) else ""
    if len(text) <= limit:
        return text
    return text[:limit] + f"\n[... {len(text) - limit} more characters left out by the grader ...]"


_SAFE_BUILTINS = ("ArithmeticError", "AssertionError", "AttributeError", "BufferError", "EOFError",
                  "FileNotFoundError", "FloatingPointError", "ImportError", "IndexError", "KeyError",
                  "LookupError", "MemoryError", "ModuleNotFoundError", "NameError",
                  "NotImplementedError", "OSError", "OverflowError", "PermissionError",
                  "RecursionError", "RuntimeError", "StopIteration", "TypeError", "UnboundLocalError",
                  "ValueError", "ZeroDivisionError")


_ERROR_CLASSES: dict[str, type] = {}


def raised(record) -> SubmissionRaised:
    record = record if isinstance(record, dict) else {}
    name = record.get("type", "")
    base = getattr(builtins, name, None) if name in _SAFE_BUILTINS and record.get("module") == "builtins" else None
    if base is None:
        return SubmissionRaised(record)
    if name not in _ERROR_CLASSES:
        _ERROR_CLASSES[name] = type(f"Submission{name}", (SubmissionRaised, base), {})
    return _ERROR_CLASSES[name](record)


def split_answer(read, n: int) -> tuple[bytes, str, bytes]:
    """(meta, printed text, payload) of an answer frame of n bytes (runtime.handle's layout: a
    length and bytes for each), read with read(k) piece by piece: the printed text is cut to
    PRINTED_LIMIT as it comes (the rest read and dropped), a JSON part over TEXT_LIMIT is refused
    before it is read, so no answer costs more memory than its arrays."""
    left = n

    def length(what: str, cap: int) -> int:
        nonlocal left
        if left < 8:
            raise Refused("a malformed answer")
        (k,) = struct.unpack(">Q", read(8))
        left -= 8
        if k > left:
            raise Refused("a malformed answer")
        if k > cap:
            raise Refused(f"{what} of {k} bytes (the grader takes at most {cap})")
        return k

    def take(k: int) -> bytes:
        nonlocal left
        data = read(k)
        if len(data) != k:
            raise Refused("a malformed answer")
        left -= k
        return data

    meta = take(length("a record of what the call used", TEXT_LIMIT))
    size = length("printed text", left)
    kept, dropped = take(min(size, PRINTED_LIMIT)), max(0, size - PRINTED_LIMIT)
    rest = dropped
    while rest:
        rest -= len(take(min(rest, 1 << 20)))
    printed = kept.decode("utf-8", "replace")
    if dropped:
        printed += f"\n[... {dropped} more bytes of printed output left out by the grader ...]"
    # The payload: its JSON part (codec.encode's first length) capped, then its arrays.
    head = length("an answer's text (its structure, strings or error message)", TEXT_LIMIT)
    payload = struct.pack(">Q", head) + take(head) + take(left)
    return meta, printed, payload
