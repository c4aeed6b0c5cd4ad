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


# Control characters (C0, DEL, C1) and the Unicode line and paragraph separators: a student's
# file name or message must not move a TA's cursor, colour a terminal or start a forged line.
_CONTROLS = re.compile("[\x00-\x1f\x7f-\x9f\u2028\u2029]")


def printable(text, keep: str = "\n\t") -> str:
    """Student-controlled text as it may be shown (a terminal, Gradescope, a spreadsheet): every
    control character except those in `keep` written as an escape (\\x1b, \\r, \\u2028)."""
    def escape(m):
        ch = m.group(0)
        return ch if ch in keep else ascii(ch)[1:-1]
    return _CONTROLS.sub(escape, str(text))


def spreadsheet_cell(value) -> str:
    """A cell of a CSV file a TA opens in a spreadsheet: no control characters, and text that
    would start a formula (=, +, -, @, a tab or a carriage return first) kept as text."""
    text = printable(value, keep="")
    return "'" + text if text[:1] in ("=", "+", "-", "@") or str(value)[:1] in ("\t", "\r") else text
