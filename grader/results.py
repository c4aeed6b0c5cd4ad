"""The results document of a grading, and its Gradescope writer.

One schema for every way of grading (`python -m grader grade`, the pytest plugin's
--gradescope-json, Gradescope's run_autograder):

    {"schema": "cs237b-grade/1", "score", "max_score", "complete", "setup_error", "notes", "warnings",
     "parts": {"1.ii": {"score", "max_score", "passed", "tests"}, ...},    # pointed parts
     "e2e":   {"1.ix": {...}},                                           # end-to-end checks
     "tests": [{"name", "problem", "part", "points", "e2e", "grader_only", "outcome", "score",
                "summary", "message", "grader_error"}, ...],
     "problems": {"1": {"status", "seconds", "attempts", "memory_mib", "output_tail"}}}
"""
from __future__ import annotations

import json
import os
import re
from pathlib import Path

from grader import layout, source

SCHEMA = "cs237b-grade/1"


def empty(submission: str = "") -> dict:
    return {"schema": SCHEMA, "submission": submission, "complete": False, "manifest_digest": None,
            "setup_error": None, "notes": [], "warnings": [], "problems": {},
            "tests": [], "parts": {}, "e2e": {}, "score": 0.0, "max_score": 0.0}


def problem_of(test: dict) -> int:
    return int(test["file"].split("/")[1].split("_")[1])    # tests/problem_N/...


def first_paragraph(message: str) -> str:
    """The failure's first paragraph: the harness puts the one-sentence message first."""
    text = (message or "").strip()
    first = re.split(r"\n\s*\n", text, maxsplit=1)[0].strip()
    return first[:600]


def merge(manifest_tests: list[dict], runs: dict, scrub=lambda text: text) -> dict:
    """One results document from the manifest (what counts) and the runs (what happened)."""
    tests, parts, e2e = [], {}, {}
    for t in manifest_tests:
        problem = problem_of(t)
        r = runs.get(problem, {}).get("results", {}).get(t["nodeid"]) or {
            "outcome": "failed", "message": f"Problem {problem} was not graded."}
        points = float(t["points"] or 0.0)  # the test list's: the same whatever ran
        outcome = r["outcome"]
        message = scrub(r.get("message") or "")
        if outcome == "skipped":                # in grading mode a skip is not a pass
            outcome, message = "failed", f"not run (skipped: {message}); in grading a skip scores zero"
        elif outcome not in ("passed", "failed"):
            outcome = "failed"
        score = points if outcome == "passed" else 0.0
        short = "" if outcome == "passed" else (scrub(r.get("sentence") or "") or first_paragraph(message))
        tests.append({"name": t["nodeid"], "problem": problem, "part": t["part"], "points": points,
                      "e2e": t["e2e"], "grader_only": bool(layout.GRADER_ONLY.search(t["file"])),
                      "outcome": outcome, "score": score, "summary": short,
                      "message": message[-6000:],
                      # the test's or the grader's own code failed (feedback.grader_fault)
                      "grader_error": outcome == "failed" and r.get("grader_error") is True})
        row = (e2e if t["e2e"] else parts).setdefault(
            t["part"], {"score": 0.0, "max_score": 0.0, "passed": 0, "tests": 0})
        row["score"] += score
        row["max_score"] += points
        row["tests"] += 1
        row["passed"] += outcome == "passed"
    order = lambda d: dict(sorted(d.items(), key=lambda kv: layout.part_key(kv[0])))
    total = sum(r["score"] for r in parts.values()) + sum(r["score"] for r in e2e.values())
    maximum = sum(r["max_score"] for r in parts.values()) + sum(r["max_score"] for r in e2e.values())
    return {"tests": tests, "parts": order(parts), "e2e": order(e2e),
            "score": total, "max_score": maximum}


def sanitize(results: dict) -> dict:
    """The document with every student-controlled string made printable (source.printable): a
    note, summary or name is one line, a message keeps its newlines and tabs; nothing else
    changes. Applied when a grading ends and again by every writer that shows the text."""
    # (a line break of the grader's own wording becomes a space; any other control an escape)
    one_line = lambda v: source.printable(v.replace("\r\n", " ").replace("\n", " "), keep="") \
        if isinstance(v, str) else v
    for key in ("notes", "warnings"):
        results[key] = [one_line(n) for n in results.get(key, [])]
    for key in ("setup_error", "submission"):
        results[key] = one_line(results.get(key))
    for t in results.get("tests", []):
        t["summary"] = one_line(t.get("summary") or "")
        t["message"] = source.printable((t.get("message") or "").replace("\r\n", "\n"))
    for p in results.get("problems", {}).values():
        if isinstance(p.get("output_tail"), str):
            p["output_tail"] = source.printable(p["output_tail"])
        if isinstance(p.get("status"), str):
            p["status"] = one_line(p["status"])
    return results


def to_gradescope(results: dict) -> dict:
    """Gradescope's results.json: one entry per test, grader-only tests after the due date.

    A grader-only test's output is its one-sentence message only (no details); the
    top-level output (always visible) lists every failing test's sentence by part, so
    students learn what to fix before the due date without seeing hidden tests' details.
    """
    results = sanitize(json.loads(json.dumps(results)))  # a copy: the caller's stays as it is
    lines = []
    if results.get("setup_error"):
        lines.append("The autograder is not set up correctly (not your fault; staff have been "
                     "told through this message): " + results["setup_error"])
    lines += results.get("notes", [])
    for label, row in results.get("parts", {}).items():
        lines.append(f"Problem {label}: {row['passed']}/{row['tests']} tests passed")
        failing = {}
        for t in results["tests"]:
            if t["part"] == label and not t["e2e"] and t["outcome"] != "passed":
                key = t["summary"] or "failed"
                failing[key] = failing.get(key, 0) + 1
        lines += [f"  - {text}" + (f" ({n} tests)" if n > 1 else "") for text, n in failing.items()]
    if results.get("e2e"):
        lines.append("End-to-end checks (run-and-report parts; they carry no points unless stated):")
        for t in results["tests"]:
            if t["e2e"]:
                lines.append(f"  {t['part']}: {t['outcome']}" + (f" - {t['summary']}" if t["outcome"] != "passed" else ""))
    tests = []
    for t in results.get("tests", []):
        hidden = t["grader_only"]
        output = t["summary"] if hidden else (
            f"{t['summary']}\n\n{t['message']}" if t["summary"] and not t["message"].startswith(t["summary"])
            else t["message"])
        tests.append({"name": f"{t['part']}{' (end-to-end)' if t['e2e'] else ''} {t['name'].split('::', 1)[-1]}",
                      "score": t["score"], "max_score": t["points"],
                      "status": "passed" if t["outcome"] == "passed" else "failed",
                      "output": output[-4000:] if t["outcome"] != "passed" else "",
                      "visibility": "after_due_date" if hidden else "visible"})
    return {"score": results.get("score", 0.0), "execution_time": round(results.get("execution_time", 0.0)),
            "output": "\n".join(lines), "visibility": "visible", "stdout_visibility": "hidden",
            "tests": tests}


def write_json(path, data) -> None:
    """Write atomically: a reader (grade_all resuming) never sees half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=1))
    os.replace(tmp, path)
