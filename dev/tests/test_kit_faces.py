"""The three faces of `kit` offer what the tests and probes use of it.

The shipped tests say `import kit`: for a student that is tests/kit.py, when grading it is
grader/kit.py, and inside a worker the probes' `kit` is grader/sandbox/worker/runtime.py. A name
that one face lacks breaks either the self-check or the grading of that part, so each name a
test or probe uses must be offered by every face it runs against."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
FACES = {"student": REPO / "tests/kit.py", "grader": REPO / "grader/kit.py",
         "worker": REPO / "grader/sandbox/worker/runtime.py"}


def offered(path: Path) -> set[str]:
    """The module-level names of a file: defs, classes, assignments, imports, and a module
    __getattr__'s literal names (grader/kit.py's PART)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names = set()
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            names.add(node.name)
            if node.name == "__getattr__":
                names |= {c.value for c in ast.walk(node) if isinstance(c, ast.Constant) and isinstance(c.value, str)}
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            names |= {n.id for t in targets for n in ast.walk(t) if isinstance(n, ast.Name)}
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names |= {(a.asname or a.name).split(".")[0] for a in node.names}
    return names


def used(paths) -> dict[str, list[str]]:
    """kit.NAME uses in files: NAME -> [file, ...]."""
    out: dict[str, list[str]] = {}
    for path in paths:
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for name in {n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute)
                     and isinstance(n.value, ast.Name) and n.value.id == "kit"}:
            out.setdefault(name, []).append(path.name)
    return out


SHIPPED_TESTS = [p for p in sorted((REPO / "tests").glob("problem_*/test_*.py")) if not p.name.endswith("_grading.py")]
GRADING_TESTS = sorted((REPO / "tests").glob("problem_*/test_*_grading.py"))
SHIPPED_PROBES = [p for p in sorted((REPO / "tests").glob("problem_*/probes_*.py")) if not p.name.endswith("_grading.py")]


@pytest.mark.parametrize("files, faces", [
    (SHIPPED_TESTS, ("student", "grader")),     # a shipped test runs in the self-check and in grading
    (GRADING_TESTS, ("grader",)),
    (SHIPPED_PROBES, ("student", "worker")),    # a shipped probe runs in the student's process or a worker
], ids=["shipped tests", "grading tests", "shipped probes"])
def test_every_face_offers_what_is_used(files, faces):
    assert files, "no files found: the layout of tests/ changed"
    missing = {face: {n: w for n, w in used(files).items() if n not in offered(FACES[face])} for face in faces}
    assert not any(missing.values()), f"kit names used but not offered: {missing}"


def test_the_faces_offer_the_same_probe_names():
    """What a probe may call (module, patch, workdir, PART) is the same on every face."""
    probe_api = {"module", "patch", "workdir", "PART"}
    for face, path in FACES.items():
        assert probe_api <= offered(path), f"{face} ({path.name}) lacks {sorted(probe_api - offered(path))}"
    student, grader = offered(FACES["student"]), offered(FACES["grader"])
    test_api = {n for n in used(SHIPPED_TESTS)}
    assert test_api <= student & grader


def test_the_check_finds_a_missing_name(tmp_path):
    """The check itself: a face without `hidden_rng` is found lacking."""
    face = tmp_path / "kit.py"
    face.write_text(FACES["student"].read_text(encoding="utf-8").replace("def hidden_rng(", "def _gone("))
    test = tmp_path / "test_x.py"
    test.write_text("import kit\nrng = kit.hidden_rng('x')\n")
    assert "hidden_rng" in used([test]) and "hidden_rng" not in offered(face)
