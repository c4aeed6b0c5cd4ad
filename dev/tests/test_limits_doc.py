"""docs/grading.md says what the code does: its "## Limits" table (each default against the
code's constant, each option against `python -m grader grade --help`) and its "## Environment
variables" table (every KIT_* / GRADE_* variable grader/ reads, and only those)."""
import importlib
import re
import subprocess
import sys
from dataclasses import fields

import pytest

from grader import points, runner
from grader.grading import Options
from grader.layout import REPO_ROOT
from grader.sandbox import limits

DOC = REPO_ROOT / "docs" / "grading.md"
D = Options()


def _const(name: str):
    """A constant of the sandbox's trusted side, wherever it lives now (client re-exports most)."""
    for module in ("grader.sandbox.client", "grader.sandbox.answers", "grader.sandbox.scripts",
                   "grader.sandbox.processes", "grader.sandbox.worker.codec", "grader.sandbox.codec"):
        try:
            found = getattr(importlib.import_module(module), name, None)
        except ImportError:
            continue
        if found is not None:
            return found
    raise AssertionError(f"no constant {name} in grader/sandbox")


def _section(title: str) -> str:
    text = DOC.read_text(encoding="utf-8")
    match = re.search(rf"^## {re.escape(title)}\n(.*?)(?=^## )", text, re.S | re.M)
    assert match, f"docs/grading.md has no section '## {title}'"
    return match.group(1)


def _table(title: str) -> list[list[str]]:
    """The rows (cells, stripped) of the first table of a section, header and rule left out."""
    rows, started = [], False
    for line in _section(title).splitlines():
        if line.startswith("|"):
            started = True
            rows.append([c.strip() for c in re.split(r"(?<!\\)\|", line.strip()[1:-1])])
        elif started:
            break
    assert len(rows) > 2, f"no table in '## {title}'"
    return rows[2:]


def _mib(n_bytes: int) -> str:
    return f"{n_bytes / 2**20:g} MiB"


def _limit_rows() -> dict:
    """{the table's first column: (texts its row must hold, options its option column names,
    the Options fields it documents)}, each text made from the code's constant."""
    time_limits = points.load().get("time_limits", {})
    default_part = float(time_limits.get("default", points.DEFAULT_TIME_LIMIT))
    own = [f"{part} {float(s):g} s" for part, s in time_limits.items() if part != "default"]
    W = limits.WALL_FACTOR
    return {
        "per test (a watchdog)": ([f"{D.per_test:g} s", f"wall cap {W * D.per_test:g} s",
                                   f"did not finish in {D.per_test:g} s",
                                   f"at most 1 + {runner.MAX_ATTEMPTS - 1} restarts per problem graded"],
                                  ["--time-limit-per-test"], ["per_test"]),
        "per problem": ([f"{D.per_problem:g} s", f"wall cap {W * D.per_problem:g} s"],
                        ["--time-limit-per-problem"], ["per_problem"]),
        "whole grading": ([f"{D.total:g} s wall"], ["--total-time-limit"], ["total"]),
        "per part, all its worker calls in one run": (
            [f"{default_part:g} s", *own, f"wall cap {W:g}x", f"replaces the {default_part:g} s default"],
            ["--time-limit-per-part"], ["per_part"]),
        "a script run by an end-to-end check": ([f"wall cap {W:g}x"], [], []),
        "address space": ([f"{D.memory_gb:g} GiB", f"{limits.MEMORY_GB:g} GiB"],
                          ["--memory-limit-gb"], ["memory_gb"]),
        "file size": ([f"{D.file_size_mb:g} MiB", f"{limits.FILE_SIZE_MB:g} MiB"],
                      ["--file-size-limit-mb"], ["file_size_mb"]),
        "disk": ([f"{limits.DISK_MB:g} MiB and {limits.DISK_FILES} files"],
                 ["KIT_SANDBOX_DISK_MB", "KIT_SANDBOX_DISK_FILES"], []),
        "processes": ([f"{D.processes}, ", f"{limits.PROCESSES}, ", "RLIMIT_NPROC"],
                      ["--process-limit"], ["processes"]),
        "printed output": ([f"{D.output_kb} KiB head and {D.output_kb} KiB tail",
                            f"{_mib(_const('PRINTED_LIMIT'))} per worker call",
                            f"{_mib(_const('OUTPUT_LIMIT'))} of stdout and of stderr per script"],
                           ["--output-limit-kb"], ["output_kb"]),
        "a worker's answer": ([f"{_mib(_const('ANSWER_LIMIT'))} in all",
                               f"{_mib(_const('TEXT_LIMIT'))} of it as text"], [], []),
        "an error's record from a worker": ([f"{_const('MESSAGE_LIMIT')} characters of message",
                                             f"the last {_const('FRAMES')} frames of {_const('FRAME_LIMIT')} characters",
                                             f"{_const('HINT_LIMIT')} of hint"], [], []),
    }


@pytest.fixture(scope="module")
def grade_help() -> str:
    proc = subprocess.run([sys.executable, "-m", "grader", "grade", "--help"], cwd=REPO_ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def test_the_limits_table_says_the_codes_defaults():
    table = {row[0]: row for row in _table("Limits")}
    expected = _limit_rows()
    assert set(table) == set(expected), \
        f"rows of the Limits table: add to or remove from this test too ({set(table) ^ set(expected)})"
    for label, (texts, options, _) in expected.items():
        row = table[label]
        assert len(row) == 4, f"{label}: the table has 4 columns (limit, default, option, what happens): {row}"
        for text in texts:
            assert text in " | ".join(row), f"the Limits row {label!r} must say {text!r} (the code's value): {row}"
        for option in options:
            assert f"`{option}`" in row[2], f"the Limits row {label!r} must name {option} in its option column"


def test_every_limit_of_a_grading_has_a_row():
    documented = {f for _, _, fs in _limit_rows().values() for f in fs}
    limit_fields = {f.name for f in fields(Options) if f.name not in ("run_as", "keep", "only")}
    assert limit_fields <= documented, f"Options fields not in the Limits table: {limit_fields - documented}"
    # The limits of the test processes and the workers are one: Options' defaults are limits'.
    assert (D.memory_gb, D.file_size_mb, D.processes) == (limits.MEMORY_GB, limits.FILE_SIZE_MB, limits.PROCESSES)


def test_every_option_the_limits_table_names_exists(grade_help):
    named = set(re.findall(r"`(--[a-z][a-z-]*)`", _section("Limits")))
    assert named, "the Limits section names no option"
    offered = set(re.findall(r"(?<![\w-])(--[a-z][a-z-]*)", grade_help))
    assert named <= offered, f"options the Limits section names that `grade --help` lacks: {named - offered}"


# --------------------------------------------------------------------------- environment
PY_READ = re.compile(r"""(?:environ\.get|getenv|environ\.setdefault)\(\s*["']((?:KIT|GRADE)_[A-Z0-9_]*)["']"""
                     r"""|environ\[\s*["']((?:KIT|GRADE)_[A-Z0-9_]*)["']\s*\](?!\s*=[^=])"""
                     r"""|["']((?:KIT|GRADE)_[A-Z0-9_]*)["']\s+(?:not\s+)?in\s+os\.environ""")
SH_READ = re.compile(r"\$\{?((?:KIT|GRADE)_[A-Z0-9_]*)")


def read_variables() -> dict[str, str]:
    """{variable: a file that reads it} over grader/ (Python) and its shell scripts."""
    found = {}
    for path in sorted((REPO_ROOT / "grader").rglob("*")):
        if not path.is_file() or "__pycache__" in path.parts:
            continue
        rel = path.relative_to(REPO_ROOT).as_posix()
        if path.suffix == ".py":
            text = path.read_text(encoding="utf-8")
            for groups in PY_READ.findall(text):
                found.setdefault(next(g for g in groups if g), rel)
        elif path.suffix == ".sh" or path.name == "run_autograder":
            code = "\n".join(ln for ln in path.read_text(encoding="utf-8").splitlines()
                             if not ln.lstrip().startswith("#"))
            for name in SH_READ.findall(code):
                found.setdefault(name, rel)
    return found


def test_the_environment_table_names_every_variable_the_grader_reads():
    rows = _table("Environment variables")
    documented = {}
    for row in rows:
        name = re.fullmatch(r"`([A-Z0-9_]+)`", row[0])
        assert name, f"the first column names one variable in backticks: {row[0]!r}"
        assert len(row) == 3 and row[1] and row[2], f"{row[0]}: who sets it and what it does: {row}"
        documented[name.group(1)] = row
    read = read_variables()
    assert len(read) > 10, f"the scan of grader/ found too few variables: {sorted(read)}"
    missing = {n: f for n, f in read.items() if n not in documented}
    assert not missing, f"read in grader/ but not in docs/grading.md's Environment variables: {missing}"
    unread = sorted(set(documented) - set(read))
    assert not unread, f"in docs/grading.md's Environment variables but read nowhere in grader/: {unread}"
