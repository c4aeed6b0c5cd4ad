"""pytest plugin that `grader grade` loads into each problem's grading process (-p grader.events).

It appends one JSON line per event to the file named by $GRADE_EVENTS, flushed at once,
so that the grader still knows what ran when the process is killed (time limit) or dies
(a submission that calls os._exit, a crash in TensorFlow):

    {"event": "collected", "tests": [{"nodeid", "part", "points", "e2e", "file"}, ...]}
    {"event": "start", "nodeid": ..., "t": unix time}
    {"event": "report", "nodeid": ..., "when": "setup|call|teardown", "outcome": ..., "message": ...}
    {"event": "finished", "exitstatus": int, "memory_mib": {...}, "notes": [grading notes]}

It decides nothing: the outcome of a test comes from the harness's own --results-json
(grader/plugin.py) when the run ends normally; these events only fill in what a killed
run could not write. Part and points come from the item's user_properties ("part",
"points", "e2e") when the harness sets them, else from the part / e2e markers.
"""
import json
import os
import re
import time

import pytest

from grader.feedback import without_rewrite_dumps

_PATH = os.environ.get("GRADE_EVENTS")
_handle = None


def _emit(record):
    global _handle
    if not _PATH:
        return
    if _handle is None:
        _handle = open(_PATH, "a", encoding="utf-8")
    _handle.write(json.dumps(record) + "\n")
    _handle.flush()


def describe(item):
    """nodeid, part label, points and e2e flag of one collected test (None part: no points)."""
    props = dict(getattr(item, "user_properties", ()) or ())
    part, points, e2e = props.get("part"), props.get("points"), props.get("e2e")
    marker = item.get_closest_marker("part")
    if part is None and marker is not None:
        part = marker.args[0] if marker.args else marker.kwargs.get("label")
        points = marker.kwargs.get("points", 1) if points is None else points
        e2e = False if e2e is None else e2e
    marker = item.get_closest_marker("e2e")
    if part is None and marker is not None:
        part = marker.args[0] if marker.args else marker.kwargs.get("label")
        points = marker.kwargs.get("points", 0) if points is None else points
        e2e = True
    return {"nodeid": item.nodeid, "part": part,
            "points": None if points is None else float(points), "e2e": bool(e2e),
            "file": item.nodeid.split("::")[0]}


def pytest_collection_finish(session):
    _emit({"event": "collected", "tests": [describe(item) for item in session.items]})


def pytest_runtest_logstart(nodeid, location):
    _emit({"event": "start", "nodeid": nodeid, "t": time.time()})


# pytest names the exception class before a failure's message ("Failed: ...",
# "grader.feedback.ExplainedFailure: ..."): internals, not the message.
_OUTCOME_PREFIX = re.compile(r"^(?:[\w.]+\.)?(?:ExplainedFailure|Failed): ")


def _short(report):
    """The failure's last line (the exception and its message), never the test's source."""
    longrepr = report.longrepr
    if longrepr is None:
        return ""
    if isinstance(longrepr, tuple):        # a skip: (path, line, reason)
        return str(longrepr[-1])
    crash = getattr(longrepr, "reprcrash", None)
    if crash is not None and getattr(crash, "message", None):
        return without_rewrite_dumps(_OUTCOME_PREFIX.sub("", crash.message))[-2000:]
    return str(longrepr).strip().splitlines()[-1][-2000:] if str(longrepr).strip() else ""


def pytest_runtest_logreport(report):
    _emit({"event": "report", "nodeid": report.nodeid, "when": report.when,
           "outcome": report.outcome, "message": "" if report.passed else _short(report)})


def _memory():
    """Peak virtual size and peak resident size of this process, in MiB (Linux only)."""
    try:
        lines = open("/proc/self/status", encoding="ascii").read().splitlines()
    except OSError:
        return {}
    found = {}
    for line in lines:
        key, _, value = line.partition(":")
        if key in ("VmPeak", "VmHWM"):
            found[key] = round(int(value.split()[0]) / 1024)
    return found


def pytest_sessionfinish(session, exitstatus):
    from grader import run  # the run's grading notes (a region that could not be found, ...)
    _emit({"event": "finished", "exitstatus": int(exitstatus), "memory_mib": _memory(),
           "notes": list(run.NOTES.values())})
    _EXIT.append(int(exitstatus))


_EXIT: list = []


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    """The grading process ends here, once everything is written: the exit handlers run (the
    workers', the zygote's and the sandbox folder's clean-up), then the process exits without
    the interpreter's teardown of TensorFlow and its objects (a second or more of CPU)."""
    if not _EXIT:
        return
    import atexit
    import sys
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        stream.flush()
    if _handle is not None:
        _handle.close()
    os._exit(_EXIT[0])
