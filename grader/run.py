"""What one grading run holds: the kit root under test, notes for the grader, the access log.

The pytest plugin sets the kit root from --kit-root; loading, the workers and the feedback read
it from here, so that no module needs another's internals.
"""
from __future__ import annotations

import hashlib
import os
import secrets
from pathlib import Path

from grader import layout

KIT_ROOT: Path = layout.REPO_ROOT
# One-off remarks for the grader ("region ... is graded with ..."): printed once per run.
NOTES: dict[str, str] = {}
# Spliced files written for a part: path -> (name shown to students, origin of each line).
SPLICED: dict[str, tuple[str, list]] = {}
# The gate sets ACCESS_LOG to a set to learn which submission code each test reaches:
# (problem, name, part) for a part's splice, (problem, name, None) for the whole file.
ACCESS_LOG: set | None = None
DEPENDS: dict[tuple, set] = {}  # such an entry -> the entries of the graded files it imports
# The node id of the running pointed test: the submission may then run only in a worker.
POINTED_TEST: str | None = None
# Probe modules besides tests/problem_N's, put beside each worker's probes: a suite of tests
# registers its own (dev/tests/conftest.py); a grading has none.
EXTRA_PROBES: list = []
FULL_TRACE = bool(os.environ.get("KIT_FULL_TRACE"))
# Drawn here, on the trusted side, once per run: the seeds of the hidden inputs. No worker sees
# it, so none can regenerate what it is tested on. KIT_HIDDEN_SEED fixes it (to replay a grading).
_HIDDEN = os.environ.get("KIT_HIDDEN_SEED") or secrets.token_hex(16)


def set_kit_root(path) -> None:
    global KIT_ROOT
    KIT_ROOT = Path(path).resolve()


def grading_reference() -> bool:
    """True when the kit under test is this repository (its regions are the reference)."""
    return KIT_ROOT == layout.REPO_ROOT


def hidden_seed(name: str) -> int:
    """A 128-bit seed for the hidden inputs called `name` (one test's data set, say): its own per
    name, new every run."""
    return int.from_bytes(hashlib.sha256(f"{_HIDDEN}:{name}".encode()).digest()[:16], "big")


def note(key: str, text: str) -> None:
    NOTES.setdefault(key, text)


def log_access(problem: int, name: str, part=None) -> None:
    """Record that a test reached the submission's `name` (its `part` splice, or whole)."""
    if ACCESS_LOG is None or not layout.is_graded(problem, name):
        return
    todo = [(problem, name, part)]
    while todo:
        entry = todo.pop()
        if entry not in ACCESS_LOG:
            ACCESS_LOG.add(entry)
            todo += DEPENDS.get(entry, ())
