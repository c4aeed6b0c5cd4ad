"""The pytest plugin of the grading suite (tests/conftest.py loads it).

    pytest tests/problem_1                             # this repository (reference or your own kit)
    pytest tests/problem_1 --kit-root=path/to/kit      # grade a submission
    pytest ... --results-json=r.json                   # every test: part, points, outcome, message
    pytest ... --gradescope-json=gs.json               # Gradescope's results format

Pointed tests carry @pytest.mark.part("1.ii", points=2); end-to-end checks carry
@pytest.mark.e2e("1.ix", causes=("1.ii", "1.viii")). What each is worth comes from
tests/points.toml (grader/points.py). Messages in the results files are short and
student-safe: the test's kit.explain sentence first, then what the submission did, then the
frames of its own code.
"""
from __future__ import annotations

import json
import os
import random
import sys
from collections import OrderedDict
from pathlib import Path

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")  # before anything imports TensorFlow
os.environ.setdefault("MPLBACKEND", "Agg")           # headless: plots go to files
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import numpy as np
import pytest

from grader import feedback, kit, layout, points, results, run, tripwire

# The tests say `import kit`: in a grading run that is grader.kit, not the students' tests/kit.py.
sys.modules["kit"] = kit


def pytest_addoption(parser):
    group = parser.getgroup("grading")
    if any(o.dest == "kit_root" for o in group.options):
        # pytest also loads conftest.py files of path-like option values: a second kit's.
        raise pytest.UsageError("write the kit root as --kit-root=DIR (with '='), not --kit-root DIR")
    group.addoption("--kit-root", default=os.environ.get("KIT_ROOT_UNDER_TEST") or str(layout.REPO_ROOT),
                    help="kit whose graded files are tested (default: $KIT_ROOT_UNDER_TEST, else "
                         "this repository)")
    group.addoption("--gradescope-json", default=None,
                    help="also write the results in Gradescope's results.json format")
    group.addoption("--results-json", default=None,
                    help="write every test's part, points, outcome and message to this JSON file")
    group.addoption("--kit-full-trace", action="store_true", default=False,
                    help="failures also show the full traceback (for kit developers)")


def pytest_configure(config):
    for line in ("part(label, points): graded test of a handout part, e.g. part('1.ii', points=2)",
                 "e2e(label, causes): end-to-end check of a handout part, e.g. e2e('1.ix', causes=('1.ii',)); "
                 "points only where tests/points.toml [e2e] gives some",
                 "slow: end-to-end runs of whole scripts (deselect with -m 'not slow')",
                 "needs_shared: uses the real data sets under ../shared/datasets"):
        config.addinivalue_line("markers", line)
    root = Path(config.getoption("--kit-root")).resolve()
    run.set_kit_root(root)
    if os.environ.get("KIT_TRIPWIRE"):  # a grading's test process: the submission is data here
        sandbox = Path(json.loads(os.environ["KIT_TRIPWIRE"])[-1])
        tripwire.forbid(*json.loads(os.environ["KIT_TRIPWIRE"]), root,
                        allow=[p / "runtime" for p in sandbox.glob("kit-sandbox-*")])
    if not any((root / f"Problem_{n}").is_dir() for n in (1, 2, 3)):
        # Not a usage error: the run goes on, the tests of the missing files fail saying so,
        # and the results files are written (a grader needs them for every submission).
        run.note("kit-root", f"The kit root {root} holds no Problem_1, Problem_2 or Problem_3 folder: "
                 "every graded file is missing (is the submission inside an extra folder?).")
    run.FULL_TRACE = run.FULL_TRACE or config.getoption("--kit-full-trace")
    config._part_results = OrderedDict()
    config._problems_run = set()
    try:
        config._points_table = points.load()
    except points.PointsFileError as exc:
        raise pytest.UsageError(str(exc)) from None


def pytest_report_header(config):
    lines = [f"kit root: {run.KIT_ROOT}"]
    if layout.datasets_dir().exists():
        lines.append(f"data sets: {layout.datasets_dir()}")
    return lines


@pytest.fixture(autouse=True)
def _seed():
    """Every test starts from the same random state (runs are deterministic)."""
    random.seed(0)
    np.random.seed(0)
    if "tensorflow" in sys.modules:
        import keras
        keras.utils.set_random_seed(0)
    yield


def _marker(item, name):
    m = item.get_closest_marker(name)
    if m is None:
        return None
    return (m.args[0] if m.args else m.kwargs["label"]), m


def part_of(item):
    """(label, marker points) of a pointed test, or None."""
    found = _marker(item, "part")
    return (found[0], float(found[1].kwargs.get("points", 1))) if found else None


def e2e_of(item):
    """(label, causes) of an end-to-end check, or None."""
    found = _marker(item, "e2e")
    return (found[0], tuple(found[1].kwargs.get("causes", ()))) if found else None


def _problem_of(item):
    for part in Path(str(item.path)).parts:
        if part.startswith("problem_") and part[8:].isdigit():
            return part[8:]
    return None


@pytest.hookimpl(tryfirst=True)  # before -m / -k deselect: a part's points never depend on the selection
def pytest_collection_modifyitems(session, config, items):
    graded = []
    for item in items:
        if _problem_of(item):
            config._problems_run.add(_problem_of(item))
        part, e2e = part_of(item), e2e_of(item)
        if part:
            graded.append((item.nodeid, part[0], part[1], False))
        elif e2e:
            graded.append((item.nodeid, e2e[0], 0.0, True))
    worth = points.test_points(graded, config._points_table)
    # Part and points of each test also as user_properties, for tools that read pytest's items
    # (grader/events.py, and through it `grader grade`).
    for item in items:
        label = (part_of(item) or e2e_of(item) or (None,))[0]
        if label is not None:
            item.user_properties += [("part", label), ("points", worth[item.nodeid]),
                                     ("e2e", part_of(item) is None)]


def pytest_collectreport(report):
    if report.failed:
        _collect_errors[report.nodeid or "(the test files)"] = str(report.longrepr).strip()[-2000:]


_collect_errors: "OrderedDict[str, str]" = OrderedDict()


def _short_message(rep, call):
    """(sentence, message) of a failed report: student-safe, no test source."""
    exc = call.excinfo.value if call.excinfo is not None else None
    if isinstance(exc, feedback.ExplainedFailure):
        return exc.sentence, str(exc.msg)
    if exc is not None:
        return None, feedback.failure_text(exc)
    return None, str(rep.longrepr)[-2000:]


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    pointed = item.get_closest_marker("part") is not None or item.get_closest_marker("e2e") is not None
    # A pointed test (and its fixtures) may run the submission's code only in a worker process
    # (kit.worker): loading refuses to import it into the trusted test process meanwhile.
    run.POINTED_TEST = item.nodeid if pointed else None
    try:
        yield
    finally:
        run.POINTED_TEST = None


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    props = dict(item.user_properties)
    e2e = e2e_of(item)
    sentence, message, grader_error = None, "", False
    if rep.failed:
        sentence, message = _short_message(rep, call)
        exc = call.excinfo.value if call.excinfo is not None else None
        grader_error = isinstance(exc, feedback.ExplainedFailure) and exc.grader_error
        if e2e:
            label, causes = e2e
            blame = (f"the likely cause is a mistake in part {', '.join(causes)} (see that part's "
                     "tests)" if causes else "see the other tests for the likely cause")
            prefix = f"End-to-end check {label} failed: {blame}."
            message = f"{prefix}\n{message}"
            rep.longrepr = f"{prefix}\n{rep.longrepr}"
    elif rep.skipped:
        longrepr = rep.longrepr
        message = longrepr[2] if isinstance(longrepr, tuple) and len(longrepr) == 3 else str(longrepr)
        message = message.removeprefix("Skipped: ")
    record = {"part": props.get("part"), "points": props.get("points"), "e2e": bool(props.get("e2e")),
              "causes": list(e2e[1]) if e2e else [], "outcome": rep.outcome,
              "sentence": sentence, "message": feedback.without_rewrite_dumps(message)[-6000:], "file": item.nodeid.split("::")[0],
              "grader_error": grader_error}
    results_ = item.config._part_results
    # A test counts as passed only if setup, call and teardown all pass.
    if (rep.when == "setup" and not rep.passed) or rep.when == "call":
        results_[item.nodeid] = record
    elif rep.when == "teardown" and rep.failed:
        record["outcome"] = "failed"
        results_[item.nodeid] = record


def score_table(config):
    """Rows of the score table: (pointed parts, end-to-end checks, total, possible)."""
    rows = {}
    for rec in config._part_results.values():
        if rec["part"] is None:
            continue
        row = rows.setdefault((rec["e2e"], rec["part"]),
                              dict(passed=0, run=0, got=0.0, of=0.0, skipped=0, skip_reason="",
                                   causes=rec["causes"]))
        if rec["outcome"] == "skipped":
            row["skipped"] += 1
            row["skip_reason"] = row["skip_reason"] or rec["message"]
            continue
        row["run"] += 1
        row["of"] += rec["points"]
        if rec["outcome"] == "passed":
            row["passed"] += 1
            row["got"] += rec["points"]
    parts = {label: row for (e2e, label), row in rows.items() if not e2e}
    for label in layout.CODE_PARTS:
        parts.setdefault(label, None)
    checks = {label: row for (e2e, label), row in rows.items() if e2e}
    total = sum(r["got"] for r in list(parts.values()) + list(checks.values()) if r)
    possible = sum(r["of"] for r in list(parts.values()) + list(checks.values()) if r)
    return parts, checks, total, possible


def _status(label, row, config):
    if row is None:
        if label.partition(".")[0] in config._problems_run:
            return "not checked here (graded by the course staff)"
        return f"not run (pytest tests/problem_{label.partition('.')[0]})"
    if row["run"] == 0:
        return f"skipped: {row['skip_reason'][:70]}"
    return ""


def pytest_sessionfinish(session, exitstatus):
    """Write the results files: in every case, also when nothing could be graded."""
    config = session.config
    records = config._part_results
    for nodeid, text in _collect_errors.items():
        records.setdefault(nodeid, {"part": None, "points": None, "e2e": False, "causes": [],
                                    "outcome": "failed", "sentence": None, "file": nodeid.split("::")[0],
                                    "message": f"could not collect {nodeid}:\n{text}"})
    path = config.getoption("--results-json")
    if path:
        Path(path).write_text(json.dumps(records, indent=1))
    path = config.getoption("--gradescope-json")
    if path:
        graded = {n: r for n, r in records.items() if r["part"] is not None and r["outcome"] != "skipped"}
        tests = [{"nodeid": n, "part": r["part"], "points": r["points"], "e2e": r["e2e"], "file": r["file"]}
                 for n, r in graded.items()]
        runs = {}
        for n, r in graded.items():
            runs.setdefault(results.problem_of(r), {"results": {}})["results"][n] = r
        doc = results.empty()
        doc.update(results.merge(tests, runs))
        parts, _, _, _ = score_table(config)
        doc["notes"] = [f"{label}: {_status(label, row, config)}" for label, row in parts.items()
                        if _status(label, row, config)] + list(run.NOTES.values())
        results.write_json(path, results.to_gradescope(doc))


def _frac(a, b) -> str:
    return f"{a:g}/{b:g}"


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    tr = terminalreporter
    if run.NOTES or _collect_errors:
        tr.section("grading notes")
        for note in run.NOTES.values():
            tr.write_line(note)
        for nodeid in _collect_errors:
            tr.write_line(f"{nodeid} could not be collected: its tests are missing from the table.")
    parts, checks, total, possible = score_table(config)
    if not config._problems_run and not any(parts.values()) and not checks:
        return  # a run of the grader's own tests: no score to show
    tr.section("score by handout part")
    tr.write_line(f"{'part':<8}{'tests passed':>14}{'points':>12}{'skipped':>9}")
    not_run = {}  # problem -> its parts, for problems this run did not touch
    for label in sorted(parts, key=layout.part_key):
        row, status = parts[label], _status(label, parts[label], config)
        if status.startswith("not run"):
            not_run.setdefault(label.partition(".")[0], []).append(label)
        elif status:
            tr.write_line(f"{label:<8}  {status}")
        else:
            tr.write_line(f"{label:<8}{_frac(row['passed'], row['run']):>14}"
                          f"{_frac(row['got'], row['of']):>12}{row['skipped']:>9}")
    for problem, labels in not_run.items():
        tr.write_line(f"{', '.join(labels)}: not run (pytest tests/problem_{problem})")
    unchecked = [label for label, row in parts.items() if (row is None or row["run"] == 0)
                 and label.partition(".")[0] not in not_run]
    left_out = [f"not checked here: {', '.join(sorted(unchecked, key=layout.part_key))}"] if unchecked else []
    left_out += [f"Problem {', '.join(not_run)} not run"] if not_run else []
    tr.write_line(f"{'total':<8}{'':>14}{_frac(total, possible):>12}"
                  + (f"   ({'; '.join(left_out)})" if left_out else ""))
    if checks:
        tr.section("end-to-end checks")
        tr.write_line("Each runs several parts together; points only where tests/points.toml gives some.")
        tr.write_line(f"{'check':<8}{'tests passed':>14}{'points':>12}   on failure, likely caused by")
        for label in sorted(checks, key=layout.part_key):
            row = checks[label]
            if row["run"] == 0:
                tr.write_line(f"{label:<8}  skipped: {row['skip_reason'][:70]}")
                continue
            failed = row["passed"] < row["run"]
            tr.write_line(f"{label:<8}{_frac(row['passed'], row['run']):>14}"
                          f"{_frac(row['got'], row['of']):>12}   "
                          + (", ".join(row["causes"]) or "-" if failed else ""))
    for option, what in (("--gradescope-json", "Gradescope results"), ("--results-json", "Results")):
        if config.getoption(option):
            tr.write_line(f"{what} written to {config.getoption(option)}")
