"""docs/grading.md lists, for every graded test, what it takes from the worker and what it
computes itself: the list must name exactly the graded tests (a new one is added there)."""
import ast
import re

from grader import layout


def graded_tests() -> set[str]:
    names = set()
    for path in sorted(layout.TESTS.glob("problem_*/test_*.py")):
        for node in ast.parse(path.read_text(encoding="utf-8")).body:
            if isinstance(node, ast.FunctionDef) and any(
                    re.search(r"mark\.(part|e2e)\(", ast.unparse(d)) for d in node.decorator_list):
                names.add(node.name)
    return names


def test_every_graded_test_says_what_it_takes_from_the_worker():
    text = (layout.REPO_ROOT / "docs" / "grading.md").read_text(encoding="utf-8")
    section = text.split("## What comes from the worker, and what the grader computes", 1)[1].split("\n## ", 1)[0]
    listed = set(re.findall(r"^\| `(test_\w+)`", section, re.M))
    graded = graded_tests()
    assert len(graded) > 30
    assert graded - listed == set(), f"graded tests missing from docs/grading.md: {sorted(graded - listed)}"
    assert listed - graded == set(), f"docs/grading.md lists tests that are not graded: {sorted(listed - graded)}"
