"""The self-checks as a pytest plugin: markers, the choice of parts, and a summary per part.

    python check.py 1.ii        # what students run (check.py calls pytest with this plugin)
    pytest tests/problem_1 --part 1.ii

A check of a part carries @pytest.mark.part("1.ii"); checks of the given code carry none and
run with --given. The summary says, part by part, passed or failed, and why.
"""
from __future__ import annotations

import os
import re
from collections import OrderedDict
from pathlib import Path

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")  # before anything imports TensorFlow
os.environ.setdefault("MPLBACKEND", "Agg")           # plots go to files
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import pytest

from kitcore import PROBLEM_OR_PART_RE as PART_RE, part_key  # noqa: E402


def pytest_addoption(parser):
    group = parser.getgroup("self-check")
    group.addoption("--part", action="append", default=[], metavar="PART",
                    help="check only this part (1.ii) or problem (1); may be repeated")
    group.addoption("--given", action="store_true", default=False,
                    help="also run the checks of the given code (tests without a part)")


def pytest_configure(config):
    for line in ("part(label, points=1): a check of a handout part, e.g. part('1.ii')",
                 "e2e(label, causes=()): a whole-script check of a handout part",
                 "slow: runs a whole script (deselect with -m 'not slow')",
                 "needs_shared: needs the course data set"):
        config.addinivalue_line("markers", line)
    for p in config.getoption("--part"):
        if not PART_RE.fullmatch(p):
            raise pytest.UsageError(f"--part {p}: write a part as 1.ii or a problem as 1")
    config._self_check = OrderedDict()
    here = Path(config.invocation_params.dir)
    if config.args_source == pytest.Config.ArgsSource.INVOCATION_DIR and \
            re.fullmatch(r"Problem_[123]", here.name) and (config.rootpath / "tests").is_dir():
        # `pytest` inside Problem_1 runs Problem 1's checks (the folder itself holds none).
        config.args[:] = [str(config.rootpath / "tests" / f"problem_{here.name[-1]}")]


def pytest_ignore_collect(collection_path, config):
    # The course staff's own tests are not part of the self-checks.
    return collection_path.name.endswith("_grading.py") or None


def _label(item):
    mark = item.get_closest_marker("part") or item.get_closest_marker("e2e")
    return mark.args[0] if mark and mark.args else None


def pytest_collection_modifyitems(config, items):
    wanted = config.getoption("--part")
    if not wanted and not config.getoption("--given"):
        return  # a plain pytest run: everything
    keep, drop = [], []
    for item in items:
        label = _label(item)
        if label is None:
            chosen = config.getoption("--given") and (
                not wanted or any(f"problem_{w.split('.')[0]}" in item.nodeid for w in wanted))
        else:
            chosen = not wanted or any(label == w or label.startswith(w + ".") for w in wanted)
        (keep if chosen else drop).append(item)
    if drop:
        config.hook.pytest_deselected(items=drop)
    items[:] = keep


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    report = yield
    if report.when == "call" or report.failed or report.skipped:
        label = _label(item) or "given code"
        entry = item.config._self_check.setdefault(label, {"passed": 0, "failed": [], "skipped": []})
        if report.failed:
            entry["failed"].append(_message(report))
        elif report.skipped:
            entry["skipped"].append(report.longrepr[2] if isinstance(report.longrepr, tuple) else "")
        elif report.when == "call":
            entry["passed"] += 1
    return report


def _message(report) -> str:
    """A failure's explanation; for a failure without one, pytest's one-line crash message."""
    full = report.longreprtext.strip()
    crash = getattr(report.longrepr, "reprcrash", None)
    if crash is None or ("\n>" not in "\n" + full and len(full) < 3000):
        return full
    return crash.message


def _code_parts(config) -> list:
    """The parts your Problem files ask code for (their region labels), in the problems run."""
    labels = set()
    for path in config.rootpath.glob("Problem_[123]/*.py"):
        text = path.read_text(encoding="utf-8", errors="replace")
        for block in text.split("######### Your code starts here #########")[1:]:
            m = re.search(r"#\s*Problem (\d) \(([ivxlc]+)\)", block[:400])
            if m:
                labels.add(f"{m.group(1)}.{m.group(2)}")
    return sorted(labels, key=part_key)


def _checks(n: int) -> str:
    return f"{n} check{'s' if n != 1 else ''}"


def _name(label: str) -> str:
    return f"Problem {label.replace('.', ' (')})" if "." in label else label


def _no_check_lines(wanted, code_parts) -> list:
    """What to do instead, for asked-for parts that have no self-check."""
    lines = []
    for w in wanted:
        if w in code_parts:
            lines.append(f"no self-check for {_name(w)}: run the part's script and compare what it "
                         "does with the handout (the course staff's tests check it)")
        elif "." in w:
            same = [p for p in code_parts if p.split(".")[0] == w.split(".")[0]]
            lines.append(f"{_name(w)} asks for no code in the Problem files (a written answer, a "
                         "plot or a run of a script): see the handout; nothing to check here. The "
                         f"parts of Problem {w.split('.')[0]} with code: {', '.join(same)}")
        else:
            lines.append(f"no self-check ran for problem {w}")
    return lines


@pytest.hookimpl(wrapper=True, tryfirst=True)
def pytest_terminal_summary(terminalreporter, exitstatus, config):
    """The self-check's table, first: before pytest's own summaries (its warnings summary)."""
    _summary(terminalreporter, config)
    return (yield)


def _summary(terminalreporter, config):
    results = config._self_check
    tr = terminalreporter
    wanted = config.getoption("--part")
    if not results:
        if wanted:
            for line in _no_check_lines(wanted, _code_parts(config)):
                tr.write_line(line)
        return
    tr.section("self-check, part by part")
    for label in sorted(results, key=lambda x: part_key(x) if x[0].isdigit() else (9, 0)):
        entry = results[label]
        if entry["failed"]:
            tr.write_line(f"FAILED  {_name(label)}: {len(entry['failed'])} of "
                          f"{_checks(len(entry['failed']) + entry['passed'])}")
            for k, text in enumerate(entry["failed"], 1):  # each failure in full: each says something else
                if len(entry["failed"]) > 1:
                    tr.write_line(f"  ({k}) of {len(entry['failed'])}:")
                for line in text.splitlines():
                    tr.write_line(f"    {line}")
        elif entry["passed"]:
            tr.write_line(f"passed  {_name(label)}: {_checks(entry['passed'])}")
        else:
            tr.write_line(f"skipped {_name(label)}: {entry['skipped'][0] if entry['skipped'] else ''}")
    problems = {label.split(".")[0] for label in results}
    unchecked = [p for p in _code_parts(config) if p.split(".")[0] in problems and p not in results
                 and (not wanted or any(p == w or p.startswith(w + ".") for w in wanted))]
    if unchecked:
        tr.write_line(f"no self-check for {', '.join(unchecked)}: run the part's script and compare with "
                      "the handout (the course staff's tests check these)")
