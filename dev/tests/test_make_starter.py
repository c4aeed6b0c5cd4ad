"""Tests of grader/commands/make_starter.py, and the CI gate on the starter kit it writes.

The gate: (b) the generated starter kit fails every graded test, each failure naming
its own part, while every test of the given code passes on it; (c) no line of any
region's solution appears anywhere in the starter kit. (a), the reference passing
every test, is the rest of this very run.
"""
import json
import os
import re
import subprocess
import sys
import textwrap

import pytest

from grader.kit import REPO_ROOT

from grader.commands import make_starter
START, END = make_starter.START, make_starter.END


def src(body: str) -> str:
    return textwrap.dedent(body).replace("START", START).replace("END", END)


def test_statement_region_keeps_hints_and_raises():
    text = src('''
        def f(x):
            """Doc."""
            START
            # Problem 1 (ii): double x.
            # Hint: multiply.
            y = 2 * x
            END
            return y
    ''')
    out, regions = make_starter.strip_source(text)
    assert "y = 2 * x" not in out
    assert "# Hint: multiply." in out and "# Problem 1 (ii): double x." in out
    assert 'raise NotImplementedError("Problem 1 (ii): implement f")' in out
    assert regions[0].can_raise
    ns = {}
    exec(compile(out, "starter", "exec"), ns)
    with pytest.raises(NotImplementedError, match=r"Problem 1 \(ii\): implement f"):
        ns["f"](1)


def test_region_inside_dict_is_emptied_without_raise():
    text = src('''
        class A:
            def g(self):
                p = {
                    "a": 1,
                    START
                    # Problem 2 (iv): pick b.
                    "b": 2,
                    END
                }
                return p
    ''')
    out, regions = make_starter.strip_source(text)
    assert '"b": 2' not in out and '"a": 1' in out
    assert not regions[0].can_raise and regions[0].where == "A.g"
    ns = {}
    exec(compile(out, "starter", "exec"), ns)
    assert ns["A"]().g() == {"a": 1}


def test_nested_function_is_named_with_its_parents():
    text = src('''
        def outer():
            def inner():
                START
                # Problem 3 (v): return one.
                return 1
                END
            return inner
    ''')
    _, regions = make_starter.strip_source(text)
    assert regions[0].message == "Problem 3 (v): implement outer.inner"


@pytest.mark.parametrize("body, problem", [
    ("def f():\n    START\n    x = 1\n    END\n", "no '# Problem N (part):' label"),
    ("def f():\n    START\n    # Problem 1 (i): x\n    x = 1\n", "never ends"),
    ("def f():\n    x = 1\n    END\n", "without a start"),
    ("START\n# Problem 1 (i): x\nx = 1\nEND\n", "not inside a function"),
    ("def f():\n    START\n    START\n    # Problem 1 (i): x\n    END\n", "inside the region"),
    ("def f():\n    ## Your code starts here ##\n", "malformed"),
])
def test_malformed_regions_are_rejected(body, problem):
    with pytest.raises(make_starter.RegionError, match=re.escape(problem)):
        make_starter.strip_source(src(body))


def test_grader_only_files_and_instructor_tools_stay_behind():
    files = {p.as_posix() for p in make_starter.kit_files()}
    assert {"Problem_1/svm_tf.py", "tests/kit.py", "tests/selfcheck.py", "check.py"} <= files
    assert not [f for f in files if f.endswith("_grading.py") or f in ("tests/points.toml", "tests/conftest.py")]
    assert not [f for f in files if f.startswith(("dev/", "grader/"))]


def graded_files():
    return sorted(p for p in REPO_ROOT.glob("Problem_*/*.py") if START in p.read_text())


def test_every_graded_file_has_regions_and_the_starter_parses(starter):
    assert graded_files(), "no graded regions found in the repository"
    for path in graded_files():
        rel = path.relative_to(REPO_ROOT)
        text = (starter / rel).read_text()
        compile(text, str(rel), "exec")
        assert "NotImplementedError(" in text, f"{rel}: no region of the starter raises"


def test_no_solution_line_reaches_the_starter_kit(starter):
    """(c): strict, line by line, across every text file of the starter kit."""
    starter_lines = {}
    for p in starter.rglob("*"):
        if p.is_file() and p.suffix in {".py", ".ipynb", ".md", ".txt", ".toml"}:
            text = p.read_text(encoding="utf-8")
            if p.suffix == ".ipynb":  # notebook sources are JSON strings
                cells = json.loads(text)["cells"]
                text = "\n".join("".join(c["source"]) for c in cells)
            for line in text.splitlines():
                starter_lines.setdefault(line.strip(), p.relative_to(starter))
    leaks = []
    for path in graded_files():
        for line in make_starter.solution_lines(path.read_text(), str(path)):
            # A line of brackets alone carries nothing of the solution.
            if re.fullmatch(r"[()\[\]{},:;]*", line) or line in {"else:", "try:", "pass"}:
                continue
            if line in starter_lines:
                leaks.append(f"{path.relative_to(REPO_ROOT)}: {line!r} appears in "
                             f"{starter_lines[line]}")
    assert not leaks, "solution lines in the starter kit:\n" + "\n".join(leaks)


def test_shipped_tests_need_no_reference(starter):
    for p in (starter / "tests").rglob("*.py"):
        if p.name in {"kit.py", "conftest.py"}:  # the harness itself defines source="ref"
            continue
        text = p.read_text()
        assert 'source="ref"' not in text and "source='ref'" not in text, \
            f"{p.relative_to(starter)} ships to students but loads the reference solution"


@pytest.mark.slow
@pytest.mark.timeout(1800)  # the whole suite in a fresh process: past pyproject's 300 s on 2 loaded cores
def test_starter_kit_fails_every_graded_test_by_name(starter, tmp_path):
    """(b): the suite against the starter kit, in a fresh process. CI leaves out the tests of
    given code marked slow (scripts and the notebook run whole, 1 of the 3 minutes; tests/ runs
    them on the reference); STARTER_ALL=1 runs every test."""
    results_path = tmp_path / "results.json"
    subset = [] if os.environ.get("STARTER_ALL") else ["-m", "part or e2e or not slow"]
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "tests", "-q", *subset,
         f"--kit-root={starter}", f"--results-json={results_path}"],
        cwd=REPO_ROOT, capture_output=True, text=True, timeout=1800)
    assert results_path.exists(), f"the suite did not run on the starter kit:\n{proc.stdout[-3000:]}" \
                                  f"\n{proc.stderr[-3000:]}"
    results = json.loads(results_path.read_text())
    # End-to-end checks (e2e) run several parts together: neither graded nor given code.
    graded = {k: v for k, v in results.items() if v["part"] and not v.get("e2e")}
    given = {k: v for k, v in results.items() if not v["part"]}
    assert graded, "no graded test ran against the starter kit"
    problems = []
    for nodeid, r in graded.items():
        problem, _, roman = r["part"].partition(".")
        name = f"Problem {problem} ({roman})"
        if r["outcome"] == "passed":
            problems.append(f"{nodeid}: graded test passes on the starter kit")
        # The explain sentence names the part anyway: look at what the submission did.
        elif r["outcome"] == "failed" and name not in r["message"].removeprefix(r.get("sentence") or ""):
            problems.append(f"{nodeid}: fails without naming {name}:\n{r['message'][-800:]}")
    for nodeid, r in given.items():
        if r["outcome"] == "failed":
            problems.append(f"{nodeid}: test of given code fails on the starter kit:\n"
                            f"{r['message'][-800:]}")
    assert not problems, "\n\n".join(problems)


def test_starter_kit_collects_its_own_tests(starter):
    proc = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q"], cwd=starter,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "_grading.py" not in proc.stdout


# Words of the grader's machinery: a student's kit needs none of them.
INTERNALS = re.compile(r"splic|worker|sandbox|reference|grader[/.]|points\.toml|kit-root", re.I)


def test_starter_ships_no_grader_internals(starter):
    """The starter's files never mention the grader's machinery (it runs the student's own code)."""
    found = []
    for p in sorted(starter.rglob("*")):
        if p.is_file() and p.suffix in {".py", ".md", ".txt", ".toml", ".ipynb", ""}:
            for n, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1):
                if INTERNALS.search(line):
                    found.append(f"{p.relative_to(starter)}:{n}: {line.strip()[:120]}")
    assert not found, "the starter mentions the grader's internals:\n" + "\n".join(found)
    assert not (starter / "grader").exists()
    assert "pytest_plugins = [\"selfcheck\"]" in (starter / "conftest.py").read_text()


def test_submission_tool_lists_the_graded_files():
    """tools/make_submission.py ships without the grader: its list of graded files is its own."""
    import importlib.util
    from grader import layout
    spec = importlib.util.spec_from_file_location("make_submission", REPO_ROOT / "tools" / "make_submission.py")
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    assert tool.GRADED == [layout.rel_path(p, n) for p in layout.GRADED for n in layout.GRADED[p]]
