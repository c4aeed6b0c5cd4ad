"""A submission's Python file read as Python reads it.

Students' editors save files with a UTF-8 byte-order mark (Windows Notepad), an encoding
cookie (`# -*- coding: latin-1 -*-`) or CRLF line ends. Python runs all of these; the grader
reads, parses and re-writes them, so it decodes them the same way first: the text it works
with is plain str with "\n" line ends, and a cookie names UTF-8, the encoding every file the
grader writes has. Its lines are split at "\n" only (lines()), as Python counts them.
"""
from __future__ import annotations

import io
import re
import tokenize
from pathlib import Path

from kitcore import imports  # noqa: F401  (one rule for sibling imports, shared with the self-check)

_COOKIE = re.compile(r"^([ \t\f]*#.*?coding[:=][ \t]*)([-\w.]+)")


def decode(data: bytes) -> str:
    """Source bytes -> text, as the interpreter decodes a module (PEP 263, PEP 3120)."""
    try:
        encoding, _ = tokenize.detect_encoding(io.BytesIO(data).readline)
    except SyntaxError:  # an unknown or contradictory cookie: Python refuses it; so does the import
        encoding = "utf-8"
    try:
        text = data.decode(encoding, errors="replace")
    except LookupError:
        text = data.decode("utf-8", errors="replace")
    text = text.removeprefix("\ufeff").replace("\r\n", "\n").replace("\r", "\n")
    lines = text.split("\n", 2)
    for i in range(min(2, len(lines))):
        if _COOKIE.match(lines[i]):
            lines[i] = _COOKIE.sub(lambda m: m.group(1) + "utf-8", lines[i], count=1)
            break
    return "\n".join(lines)


def lines(text: str) -> list[str]:
    """The lines of decoded source as Python counts them: split at "\n" only. str.splitlines()
    also breaks at \x0b, \x0c, \x1c-\x1e, \x85, U+2028 and U+2029, which Python keeps inside a
    line (a comment pasted from a PDF holds them), so its line numbers and splices would be off."""
    parts = text.split("\n")
    if parts[-1] == "":
        parts.pop()   # a final "\n" ends the last line; it does not start another
    return parts


def read(path) -> str:
    return decode(Path(path).read_bytes())
