"""Grading suite plumbing: --kit-root, part markers and the per-part score table.

    pytest                                   # this repository (reference or your own kit)
    pytest --kit-root=path/to/submission     # grade a submission
    pytest --gradescope-json results.json    # also write Gradescope's results format
"""
import json
import os
import random
from collections import OrderedDict
from pathlib import Path

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")  # before anything imports TensorFlow
os.environ.setdefault("TF_ENABLE_ONEDNN_OPTS", "0")  # TF 2.21 prints its oneDNN notice regardless
os.environ.setdefault("MPLBACKEND", "Agg")           # headless: plots go to files
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import numpy as np
import pytest

import kit


def pytest_addoption(parser):
    group = parser.getgroup("grading")
    if any(o.dest == "kit_root" for o in group.options):
        # pytest also loads conftest.py files of path-like option values: a second kit's.
        raise pytest.UsageError("write the kit root as --kit-root=DIR (with '='), not --kit-root DIR")
    group.addoption("--kit-root", default=str(kit.REPO_ROOT),
                    help="kit whose graded files are tested (default: this repository)")
    group.addoption("--gradescope-json", default=None,
                    help="also write the results in Gradescope's results.json format")
    group.addoption("--results-json", default=None,
                    help="write every test's part, outcome and message to this JSON file")
    group.addoption("--kit-full-trace", action="store_true", default=False,
                    help="explained failures also show the full traceback (for kit developers)")


def pytest_configure(config):
    root = Path(config.getoption("--kit-root")).resolve()
    if not (root / "Problem_1").is_dir() and not (root / "Problem_2").is_dir() \
            and not (root / "Problem_3").is_dir():
        raise pytest.UsageError(f"--kit-root {root} holds no Problem_1/2/3 folder")
    kit.set_kit_root(root)
    kit.FULL_TRACE = kit.FULL_TRACE or config.getoption("--kit-full-trace")
    config._part_results = OrderedDict()


def pytest_report_header(config):
    return [f"kit root: {kit.KIT_ROOT}", f"data sets: {kit.datasets_dir()}"]


@pytest.fixture(autouse=True)
def _seed():
    """Every test starts from the same random state (runs are deterministic)."""
    random.seed(0)
    np.random.seed(0)
    import sys
    if "tensorflow" in sys.modules:
        import keras
        keras.utils.set_random_seed(0)
    yield


def _part_of(item):
    m = item.get_closest_marker("part")
    if m is None:
        return None
    label = m.args[0] if m.args else m.kwargs["label"]
    return label, float(m.kwargs.get("points", 1))


def _e2e_of(item):
    """(label, causes) of an end-to-end check, or None."""
    m = item.get_closest_marker("e2e")
    if m is None:
        return None
    label = m.args[0] if m.args else m.kwargs["label"]
    return label, tuple(m.kwargs.get("causes", ()))


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    part = _part_of(item)
    results = item.config._part_results
    e2e = _e2e_of(item)
    if e2e and rep.failed:
        label, causes = e2e
        blame = (f"the likely cause is a mistake in part {', '.join(causes)} (see that part's tests)"
                 if causes else "see the other tests for the likely cause")
        rep.longrepr = f"End-to-end check {label} failed: {blame}.\n{rep.longrepr}"
    # A test counts as passed only if setup, call and teardown all pass.
    if rep.when == "setup" and not rep.passed:
        results[item.nodeid] = (part, rep.outcome, str(rep.longrepr))
    elif rep.when == "call":
        results[item.nodeid] = (part, rep.outcome, "" if rep.passed else str(rep.longrepr))
    elif rep.when == "teardown" and rep.failed:
        results[item.nodeid] = (part, "failed", str(rep.longrepr))


def _part_key(label):
    problem, _, roman = label.partition(".")
    numerals = {"i": 1, "v": 5, "x": 10}
    value, prev = 0, 0
    for ch in reversed(roman):
        n = numerals.get(ch, 0)
        value, prev = (value - n, prev) if n < prev else (value + n, n)
    return (problem, value)


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    if kit.NOTES:
        terminalreporter.section("grading notes")
        for note in kit.NOTES.values():
            terminalreporter.write_line(note)
    results = config._part_results
    path = config.getoption("--results-json")
    if path:
        Path(path).write_text(json.dumps(
            {nodeid: {"part": part and part[0], "points": part and part[1], "outcome": outcome,
                      "message": text[-6000:]}
             for nodeid, (part, outcome, text) in results.items()}, indent=1))
    results = {k: v for k, v in results.items() if v[0] is not None}
    if not results:
        return
    table = {}
    for (label, points), outcome, _ in results.values():
        row = table.setdefault(label, [0, 0, 0.0, 0.0, 0])
        if outcome == "skipped":
            row[4] += 1
            continue
        row[1] += 1
        row[3] += points
        if outcome == "passed":
            row[0] += 1
            row[2] += points
    tr = terminalreporter
    tr.section("score by handout part")
    tr.write_line(f"{'part':<8}{'tests passed':>14}{'points':>14}{'skipped':>9}")
    total, possible = 0.0, 0.0
    for label in sorted(table, key=_part_key):
        passed, run, got, of, skipped = table[label]
        total, possible = total + got, possible + of
        tr.write_line(f"{label:<8}{f'{passed}/{run}':>14}{f'{got:g}/{of:g}':>14}{skipped:>9}")
    tr.write_line(f"{'total':<8}{'':>14}{f'{total:g}/{possible:g}':>14}")
    path = config.getoption("--gradescope-json")
    if path:
        tests = [{"name": f"{label} {nodeid}", "score": points if outcome == "passed" else 0.0,
                  "max_score": points, "output": text[-4000:]}
                 for nodeid, ((label, points), outcome, text) in results.items()
                 if outcome != "skipped"]
        Path(path).write_text(json.dumps({"score": total, "tests": tests}, indent=1))
        tr.write_line(f"Gradescope results written to {path}")
