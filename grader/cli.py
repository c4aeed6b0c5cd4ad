"""What the command lines share (grade, grade-all, make-starter, make-autograder, dev/gate.py,
dev/hostile.py): one meaning per option name, and old spellings that fail loudly.

    -o/--out FILE      a file the command writes        --out-dir DIR   a folder it writes
    -p/--problems 1,2  a comma list of problem numbers  -j/--jobs N     work done at once
    --keep             a switch (keep the work folder)  --keep-dir DIR  keep it, here

An option whose meaning changed (grade-all's --out was a folder) is kept hidden: given, it
stops the command with one line naming the new spelling, so an old script fails clearly.
"""
from __future__ import annotations

import argparse
import sys

PROBLEMS = (1, 2, 3)


def moved(parser: argparse.ArgumentParser, flag: str, prefix: str, message: str, takes_value: bool = True):
    """A hidden `flag` that exits (status 2) printing `prefix: message`."""

    class Moved(argparse.Action):
        def __call__(self, parser, namespace, values, option_string=None):
            print(f"{prefix}: {message}", file=sys.stderr)
            sys.exit(2)

    parser.add_argument(flag, nargs="?" if takes_value else 0, action=Moved, help=argparse.SUPPRESS)


def problem_list(parser: argparse.ArgumentParser, text: str) -> list[int]:
    """"1,3" -> [1, 3]; anything else is a usage error."""
    try:
        found = sorted({int(p) for p in text.split(",") if p.strip()})
    except ValueError:
        parser.error(f"--problems must list problem numbers like 1,2,3, not {text!r}")
    if not found or any(p not in PROBLEMS for p in found):
        parser.error(f"--problems must name some of {', '.join(map(str, PROBLEMS))}, not {text!r}")
    return found


def shard(parser: argparse.ArgumentParser, text: str | None) -> tuple[int, int] | None:
    """"2/4" -> (2, 4): the second of four shards (1-based); None stays None."""
    if text is None:
        return None
    try:
        k, n = (int(x) for x in text.split("/"))
    except ValueError:
        parser.error(f"--shard must be K/N, e.g. 2/4, not {text!r}")
    if not 1 <= k <= n:
        parser.error(f"--shard {text}: K must be between 1 and N")
    return k, n
