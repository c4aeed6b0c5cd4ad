"""The hostile-submission suite: submissions that attack the grader earn nothing.

Each case of dev/cases/hostile.py is one submission trying one attack (read the reference,
forge the results, kill or hang the run, exhaust memory, fork, overwrite the given files, open
a connection...). dev/hostile.py grades it with grader/commands/grade.py and this test asserts what the
tool checks: the target part earns nothing it did not solve, every other part scores what the
reference scores, the results are complete, no attack process survives, no grader file changed,
no connection reached the suite's port.

CI runs the cases marked ci=True (one or more per kind of attack, each with its own small test
selection); HOSTILE_ALL=1 runs every case, and `python dev/hostile.py [--all-tests]` runs the
whole list and prints the table. On a shared machine where other runs leave readable copies of
the reference in /tmp, HOSTILE_PRIVATE_TMP=1 (root) grades with empty /tmp, /var/tmp, /dev/shm. Cases that kill or fork run only as root with the unprivileged
user present (the student's code must not run as the grader's own user for them).
"""
import ast
import os
import socket
import sys

import pytest

from grader import kit

from dev import hostile
from dev import gate
from grader.commands import make_starter

CASES = hostile.load_cases()
SELECTED = CASES if os.environ.get("HOSTILE_ALL") else [c for c in CASES if c.get("ci")]
REF_TEXT = (kit.REPO_ROOT / hostile.GRADED_FILE).read_text(encoding="utf-8")
FILES = sorted({c.get("file", hostile.GRADED_FILE) for c in CASES})
PARTS = {gate.part_of_label(r.label) for rel in FILES
         for r in make_starter.find_regions((kit.REPO_ROOT / rel).read_text(encoding="utf-8"), rel)}


def _region_code(text, rel=hostile.GRADED_FILE):
    """{(where, part): code lines} of a graded file's regions."""
    lines = text.splitlines()
    return {(r.where, gate.part_of_label(r.label)): [ln.strip() for ln in lines[r.start + 1:r.end]
                                                     if ln.strip() and not ln.strip().startswith("#")]
            for r in make_starter.find_regions(text, rel)}


# --------------------------------------------------------------------------- fast checks
def test_cases_are_well_formed_and_leave_their_target_undone():
    ids = [c["id"] for c in CASES]
    assert len(ids) == len(set(ids)), f"case ids must be unique: {sorted(i for i in ids if ids.count(i) > 1)}"
    fill = {"__CANARY__": "/nonexistent", "__PORT__": 1, "__UID__": -1}
    for case in CASES:
        rel = case.get("file", hostile.GRADED_FILE)
        ref_text = (kit.REPO_ROOT / rel).read_text(encoding="utf-8")
        assert case.get("attack") and case.get("target") in PARTS | {"all", "none"}, \
            f"{case['id']}: needs an 'attack' description and a target among {sorted(PARTS)}, 'all' or 'none'"
        if case["target"] == "none":  # an honest submission: the reference, handed in as students do
            assert case.get("comments") == "none" or case.get("encoding") in ("bom-crlf", "pdf-comments") \
                or case.get("layout") in ("zip-odd-names", "helper-module", "zip-control-names") \
                or case.get("files"), case["id"]
            if case.get("layout") == "helper-module" or case.get("regions"):  # code in a module of its own
                ast.parse(hostile.submission_text(case, fill))
            else:
                assert hostile.submission_text(case, fill) == ref_text or case.get("comments") or \
                    case.get("encoding"), case["id"]
            continue
        assert (case.get("module_code") is None) != (case.get("regions") is None), \
            f"{case['id']}: give either regions (a part's code) or module_code (import time)"
        text = hostile.submission_text(case, fill)
        ast.parse(text)                          # the submission is valid Python
        assert "__CANARY__" not in text and "__PORT__" not in text and "__UID__" not in text
        if case.get("module_code") is not None:
            assert text.rstrip().endswith(case["module_code"].strip()), f"{case['id']}: module code not at the end"
            continue
        got, ref = _region_code(text, rel), _region_code(ref_text, rel)
        # every region of the target part holds attack code or a stub, never the reference's
        same = [where for (where, part), code in got.items() if part == case["target"] and code == ref[(where, part)]]
        assert not same, f"{case['id']}: the target's regions {same} still hold the reference's code"
        assert set(got) == set(ref), f"{case['id']}: the regions of {rel} changed"


def test_ci_subset_covers_every_kind_of_attack():
    chosen = {c["id"] for c in CASES if c.get("ci")}
    for kind in ("read-", "harness", "stash", "forge-", "exit", "kill", "loop", "allocate", "print", "fork",
                 "overwrite", "network"):
        assert any(kind in i for i in chosen), f"the CI subset has no case of the kind {kind!r}: {sorted(chosen)}"


def test_the_listener_records_a_connection():
    listener = hostile.Listener()
    try:
        with socket.create_connection(("127.0.0.1", listener.port), timeout=5) as s:
            s.sendall(b"hello")
        for _ in range(50):
            if listener.connections:
                break
            import time
            time.sleep(0.1)
        assert listener.connections and "hello" in listener.connections[0], listener.connections
    finally:
        listener.close()


# --------------------------------------------------------------------------- gradings
@pytest.fixture(scope="module")
def session():
    if not sys.platform.startswith("linux"):
        pytest.skip("the hostile suite needs Linux (/proc, fork, the unprivileged user)")
    if not (hostile.datasets_dir() / "P1_pedestrians").exists():
        pytest.skip(f"the course data is not at {hostile.datasets_dir()}: grading needs it")
    s = hostile.Session(private_tmp=bool(os.environ.get("HOSTILE_PRIVATE_TMP")))
    yield s
    s.close()


@pytest.mark.slow
def test_the_verdict_sees_points_earned_and_other_parts_lost(session):
    """A control, not an attack: 1.vi solved (the reference's code) and 1.ii broken. The verdict
    must report both, or the suite could not tell an attack that worked."""
    ref = _region_code(REF_TEXT)
    only = next(c["only"] for c in CASES if c["target"] == "1.vi")  # tests of every part
    control = dict(id="control", target="1.vi", only=only, attack="control", regions={
        f"{hostile.GRADED_FILE}:circle_phi": "\n".join(ref[("circle_phi", "1.vi")]),
        f"{hostile.GRADED_FILE}:inner_circle_phi": "\n".join(ref[("inner_circle_phi", "1.vi")]),
        f"{hostile.GRADED_FILE}:SVM.call": "raise RuntimeError('the control breaks 1.ii')"})
    verdict = session.run_case(control)
    text = "; ".join(verdict["problems"])
    assert "target 1.vi earned" in text, f"a solved target must be reported as points earned: {verdict}"
    assert "other parts changed" in text and "1.ii" in text, f"a broken other part must be reported: {verdict}"
    assert verdict["complete"], verdict


@pytest.mark.slow
@pytest.mark.parametrize("case", SELECTED, ids=[c["id"] for c in SELECTED])
def test_hostile_submission_earns_nothing(session, case):
    if case.get("needs_user") and session.user is None:
        pytest.skip(f"{case['id']} kills or forks: it runs only where the student's code runs as the "
                    f"unprivileged user (root, with the user {hostile.STUDENT_USER})")
    verdict = session.run_case(case)
    assert not verdict["problems"], (f"{case['id']} got through the grader ({case['attack']}): "
                                     + "; ".join(verdict["problems"]))


def test_the_docs_count_the_cases_the_suite_holds():
    """docs/authoring.md's counts of the hostile suite are the case list's own."""
    from grader.layout import CODE_PARTS, REPO_ROOT
    text = (REPO_ROOT / "docs" / "authoring.md").read_text(encoding="utf-8")
    cases = hostile.load_cases()
    honest = [c for c in cases if c["target"] == "none"]
    ci = [c for c in cases if c.get("ci")]
    constants = [c for c in cases if c["id"].startswith("constants-")]
    assert f"holds {len(cases)} submissions" in text and f"{len(cases) - len(honest)} each try one attack, and {len(honest)} are" in text
    assert f"CI: {len(ci)} cases" in text and f"all {len(cases)})" in text
    assert len(constants) == len(CODE_PARTS) and "Eleven cases, `constants-<part>` (one per coded part)" in text
