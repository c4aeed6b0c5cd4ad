"""The kit's layout: which files students fill in, the handout's parts, where the data is."""
from __future__ import annotations

import os
import re
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
TESTS = REPO_ROOT / "tests"

# Files students fill in; everything else in a Problem folder is given code.
GRADED = {1: ("svm_tf",), 2: ("retrain", "classify", "detect"), 3: ("A2C",)}
GIVEN = {1: ("utils", "HOG"), 2: ("utils", "arguments"), 3: ("cartpole-test", "a2c_utils")}

# Files the kit has in every Problem folder besides the given code: the self-check's launcher.
KIT_TOOLS = ("check",)

# Every handout part that asks for code, in handout order.
CODE_PARTS = ("1.ii", "1.vi", "1.viii", "2.i", "2.ii", "2.iii", "2.vi", "2.vii", "2.x", "2.xii", "3.v")

# The tests a grading runs: those that carry points or are end-to-end checks (a pytest -m expression).
SELECT = "part or e2e"

# Tests that stay with the graders (the starter kit ships the others).
GRADER_ONLY = re.compile(r"(^|/)test_[^/]*_grading\.py$")

# The real data sets each problem's graded tests read, under datasets_dir().
DATA = {1: ("P1_pedestrians/pedestrian_dataset.npz",), 2: ("P2_cats_and_dogs",), 3: ()}
# Where a student puts each data set in the kit (the handout's places), by data-set folder.
KIT_DATA_PLACES = {"P1_pedestrians": "Problem_1", "P2_cats_and_dogs": "Problem_2/datasets"}

PART_RE = re.compile(r"([123])\.([ivxlc]+)")
_ROMAN = {"i": 1, "v": 5, "x": 10, "l": 50, "c": 100}


def rel_path(problem: int, name: str) -> str:
    """'Problem_1/svm_tf.py': a kit file as students know it."""
    return f"Problem_{problem}/{name}.py"


def is_graded(problem: int, name: str) -> bool:
    return name in GRADED.get(problem, ())


def is_helper(problem: int, name: str) -> bool:
    """Whether Problem_<problem>/<name>.py of a submission is a module of the student's own
    (taken with the graded files): importable, and not named like a file of the kit's folder
    (in any case: the kit's own file is used in its place)."""
    kit = {n.lower() for n in GRADED.get(problem, ()) + GIVEN.get(problem, ()) + KIT_TOOLS}
    return name.isidentifier() and name.lower() not in kit


def helper_files(root, problem: int) -> dict[str, Path]:
    """The student's own modules in `root`/Problem_<problem>/ (no links): name -> path."""
    try:
        entries = sorted((Path(root) / f"Problem_{problem}").iterdir())
    except OSError:
        return {}
    return {p.stem: p for p in entries
            if p.suffix == ".py" and is_helper(problem, p.stem) and not p.is_symlink() and p.is_file()}


def roman_value(numeral: str) -> int:
    total = 0
    for ch, nxt in zip(numeral, numeral[1:] + " "):
        value = _ROMAN.get(ch, 0)
        total += -value if _ROMAN.get(nxt, 0) > value else value
    return total


def part_key(label: str) -> tuple[int, int]:
    """Sort key of a part label ('2.xii' after '2.x'), the handout's order."""
    problem, _, roman = label.partition(".")
    return (int(problem) if problem.isdigit() else 0, roman_value(roman))


def part_label(part: str) -> str:
    """'1.ii' -> 'Problem 1 (ii)', the label the regions carry."""
    problem, _, roman = part.partition(".")
    return f"Problem {problem} ({roman})"


def part_of_label(label: str) -> str:
    """'Problem 1 (ii)' -> '1.ii'."""
    m = re.fullmatch(r"Problem (\d+) \(([ivxlc]+)\)", label)
    if not m:
        raise ValueError(f"not a part label: {label!r}")
    return f"{m.group(1)}.{m.group(2)}"


def check_part(part: str, problem: int | None = None) -> str:
    if not PART_RE.fullmatch(str(part)) or (problem is not None and not str(part).startswith(f"{problem}.")):
        want = f"'{problem}.ii' for Problem {problem}" if problem else "'1.ii'"
        raise ValueError(f"part must look like {want}, not {part!r}")
    return str(part)


def datasets_dir() -> Path:
    """Where the real data sets live: $KIT_DATASETS, else ../shared/datasets beside the repository."""
    env = os.environ.get("KIT_DATASETS")
    return Path(env) if env else REPO_ROOT.parent / "shared" / "datasets"
