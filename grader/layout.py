"""The kit's layout: which files students fill in, the handout's parts, where the data is."""
from __future__ import annotations

import functools
import os
import re
import sys
from pathlib import Path

import kitcore  # tests/kitcore.py (grader/__init__ puts tests/ on the path)
from kitcore import GIVEN, GRADED, PART_RE, part_key, part_label, part_of_label, roman_value  # noqa: F401

REPO_ROOT = Path(__file__).resolve().parents[1]
TESTS = REPO_ROOT / "tests"

# Files the kit has in every Problem folder besides the given code: the self-check's launcher.
KIT_TOOLS = ("check",)

# The markers of a graded region (the original starter's); its first comment names its part.
START = "######### Your code starts here #########"
END = "######### Your code ends here #########"
LABEL_RE = re.compile(r"^\s*#\s*(Problem \d+ \([ivxlc]+\))")


def code_parts(root=None) -> tuple[str, ...]:
    """Every handout part that asks for code, in handout order: the labels of the graded regions
    of the reference's files (the first line after each start marker)."""
    found = set()
    for problem, names in GRADED.items():
        for name in names:
            path = Path(root or REPO_ROOT) / rel_path(problem, name)
            lines = path.read_text(encoding="utf-8-sig").split("\n") if path.is_file() else []
            for line, after in zip(lines, lines[1:]):
                m = LABEL_RE.match(after) if line.strip() == START else None
                if m:
                    found.add(part_of_label(m.group(1)))
    return tuple(sorted(found, key=part_key))

def own_code() -> list[Path]:
    """The repository's code a trusted process runs: the grader, the tests and the given files.
    The tripwire allows them even where a submission's folder holds them (an instructor grading
    the repository itself in place)."""
    given = [REPO_ROOT / rel_path(p, name) for p, names in GIVEN.items() for name in names]
    return [REPO_ROOT / "grader", REPO_ROOT / "tests", *given]


# End-to-end checks of one part's code inside the given program: their workers run the
# repository's file with only the submission's regions of that part in it (a submission's own
# edits of the given code, a hand-set Actor or a training loop that does nothing, cannot pass).
E2E_IN_GIVEN_CODE = {"3.vi": "3.v"}

# The tests a grading runs: those that carry points or are end-to-end checks (a pytest -m expression).
SELECT = "part or e2e"

# Tests that stay with the graders (the starter kit ships the others).
GRADER_ONLY = re.compile(r"(^|/)test_[^/]*_grading\.py$")

# The real data sets each problem's graded tests read, under datasets_dir().
DATA = {1: ("P1_pedestrians/pedestrian_dataset.npz",), 2: ("P2_cats_and_dogs",), 3: ()}
KIT_DATA_PLACES = kitcore.DATA_PLACES


def rel_path(problem: int, name: str) -> str:
    """'Problem_1/svm_tf.py': a kit file as students know it."""
    return f"Problem_{problem}/{name}.py"


def is_graded(problem: int, name: str) -> bool:
    return name in GRADED.get(problem, ())


def is_helper(problem: int, name: str) -> bool:
    """Whether Problem_<problem>/<name>.py of a submission is a module of the student's own
    (taken with the graded files): importable, not named like a file of the kit's folder (in any
    case: the kit's own file is used in its place), and shadowing nothing (helper_refusal)."""
    kit = {n.lower() for n in GRADED.get(problem, ()) + GIVEN.get(problem, ()) + KIT_TOOLS}
    return name.isidentifier() and name.lower() not in kit and helper_refusal(name) is None


# Names the grader, its workers and the self-check import besides the libraries and probes.
KIT_MODULES = ("kit", "kitcore", "grader", "tests", "dev", "tools", "selfcheck", "check", "conftest",
               "sitecustomize", "usercustomize", "pytest", "_pytest")
_PROBLEM_PACKAGE = re.compile(r"problem[_-]?\d+", re.IGNORECASE)


@functools.lru_cache(maxsize=1)
def shadowed_names() -> frozenset:
    """Lower-cased top-level module names a student's helper may never take: the standard
    library, every installed distribution's and importable module's (numpy, tensorflow, ...),
    the kit's own modules and every module of tests/ (probes, support, bars)."""
    import importlib.metadata
    import pkgutil
    names = set(sys.stdlib_module_names) | set(sys.builtin_module_names) | set(KIT_MODULES)
    try:
        names |= set(importlib.metadata.packages_distributions())
    except Exception:  # a broken distribution's metadata: the importable names still count
        pass
    cwd = os.getcwd()
    names |= {m.name for m in pkgutil.iter_modules([p for p in sys.path if p and p != cwd])}
    names |= _kit_names()
    names |= {p.name for p in REPO_ROOT.iterdir() if p.is_dir() and p.name.isidentifier()}
    return frozenset(n.lower() for n in names)


@functools.lru_cache(maxsize=1)
def _kit_names() -> frozenset:
    """Lower-cased names of the kit's own modules: KIT_MODULES and every module of tests/."""
    return frozenset({m.lower() for m in KIT_MODULES} | {p.stem.lower() for p in TESTS.rglob("*.py")})


def helper_refusal(name: str) -> str | None:
    """Why a student's module `name` is not taken (it could shadow something the worker, the given
    files or the grader import), or None."""
    low = name.lower()
    if _PROBLEM_PACKAGE.fullmatch(low):
        return "the grader's probe packages are named so"
    if low in _kit_names():
        return "the kit has a module of that name"
    if low in shadowed_names():
        return "a module of the standard library or of an installed package has that name"
    return None


def helper_files(root, problem: int) -> dict[str, Path]:
    """The student's own modules in `root`/Problem_<problem>/ (no links): name -> path."""
    try:
        entries = sorted((Path(root) / f"Problem_{problem}").iterdir())
    except OSError:
        return {}
    return {p.stem: p for p in entries
            if p.suffix == ".py" and is_helper(problem, p.stem) and not p.is_symlink() and p.is_file()}


def check_part(part: str, problem: int | None = None) -> str:
    if not PART_RE.fullmatch(str(part)) or (problem is not None and not str(part).startswith(f"{problem}.")):
        want = f"'{problem}.ii' for Problem {problem}" if problem else "'1.ii'"
        raise ValueError(f"part must look like {want}, not {part!r}")
    return str(part)


CODE_PARTS = code_parts()


def datasets_dir() -> Path:
    """Where the real data sets live: $KIT_DATASETS, else ../shared/datasets beside the repository."""
    return kitcore.datasets_dir(REPO_ROOT)
