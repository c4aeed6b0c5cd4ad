"""Tests of dev/gate.py, the mutation / variant gate, and its CI run.

CI grades a fixed representative subset (`gate.py --ci`: per handout part the first variant and
the first mutant of the list, and the cases marked ci=True); `python dev/gate.py` grades the
whole list of dev/cases/gate_p*.py. The gate itself is
checked on cases with a known wrong label: a "variant" that is a mistake and a "mutant" that
is the reference's own code must both be reported as wrong verdicts (exit 1).
"""
import json
import subprocess
import sys
import textwrap

import pytest

from dev import gate
from grader.commands import make_starter
from grader.layout import CODE_PARTS, REPO_ROOT

SVM = "Problem_1/svm_tf.py"


def run_gate(*args, timeout=900):
    return subprocess.run([sys.executable, "dev/gate.py", *args], cwd=REPO_ROOT,
                          capture_output=True, text=True, timeout=timeout)


def test_a_region_body_replaces_the_code_and_keeps_the_label():
    text = (REPO_ROOT / SVM).read_text()
    out = gate.apply_regions({SVM: text}, {f"{SVM}:loss": "total_loss = 42.0  # case body"})[SVM]
    regions = {r.where: r for r in make_starter.find_regions(out, SVM)}
    lines = out.splitlines()
    body = lines[regions["loss"].start + 1:regions["loss"].end]
    assert "    total_loss = 42.0  # case body" in body
    assert regions["loss"].label == "Problem 1 (ii)"
    assert not [ln for ln in body if ln.strip() and not ln.strip().startswith("#") and "42.0" not in ln]
    # Every other region is untouched.
    ref = {r.where: r for r in make_starter.find_regions(text, SVM)}
    ref_lines = text.splitlines()
    for where in ("SVM.call", "circle_phi", "get_hog_data"):
        assert lines[regions[where].start:regions[where].end] == ref_lines[ref[where].start:ref[where].end]


def test_regions_sharing_a_function_are_told_apart_by_part():
    rel = "Problem_2/retrain.py"
    text = (REPO_ROOT / rel).read_text()
    out = gate.apply_regions({rel: text}, {f"{rel}:retrain@2.iii": "model = None  # the 2.iii one"})[rel]
    (ii, iii) = [r for r in make_starter.find_regions(out, rel) if r.where == "retrain"]
    assert "model = None  # the 2.iii one" in "\n".join(out.splitlines()[iii.start:iii.end])
    assert "the 2.iii one" not in "\n".join(out.splitlines()[ii.start:ii.end])
    with pytest.raises(gate.CaseError, match="2 regions"):
        gate.apply_regions({rel: text}, {f"{rel}:retrain": "pass"})
    with pytest.raises(gate.CaseError, match="0 regions"):
        gate.apply_regions({SVM: (REPO_ROOT / SVM).read_text()}, {f"{SVM}:no_such_function": "pass"})


@pytest.mark.parametrize("kind, points, ok", [
    ("variant", {"1.ii": [3, 3], "1.vi": [2, 2]}, True),
    ("variant", {"1.ii": [2, 3], "1.vi": [2, 2]}, False),
    ("mutant", {"1.ii": [1, 3], "1.vi": [2, 2]}, True),
    ("mutant", {"1.ii": [3, 3], "1.vi": [2, 2]}, False),   # not caught
    ("mutant", {"1.ii": [1, 3], "1.vi": [1, 2]}, False),   # blamed on another part too
    ("mutant", {"1.ii": [3, 3], "1.vi": [1, 2]}, False),   # blamed on another part only
])
def test_verdicts(kind, points, ok):
    assert gate.verdict({"kind": kind, "part": "1.ii"}, points)[0] is ok


def test_ci_subset_has_a_variant_and_a_mutant_of_every_code_part():
    chosen = gate.ci_subset(gate.all_cases(gate.PROBLEMS))
    have = {(c["part"], c["kind"]) for c in chosen}
    missing = [f"{p} {k}" for p in CODE_PARTS for k in ("variant", "mutant") if (p, k) not in have]
    assert not missing, f"dev/cases/gate_p*.py lack cases for: {', '.join(missing)}"
    every = gate.all_cases(gate.PROBLEMS)
    assert len(every) >= 40, f"the gate needs at least 40 cases, the lists hold {len(every)}"
    # Regions without their comments: a correct file and a mistake, in every problem (whole list),
    # a correct file of every problem in the subset.
    for problem in gate.PROBLEMS:
        kinds = {c["kind"] for c in every if c["problem"] == problem and c.get("comments") == "none"}
        assert kinds == {"variant", "mutant"}, (problem, kinds)
        assert any(c["problem"] == problem and c.get("comments") == "none" for c in chosen), problem


def test_a_case_without_comments_has_no_comment_left_in_any_region():
    case = next(c for c in gate.all_cases([1]) if c["id"] == "p1-reference-no-comments")
    text = gate.strip_region_comments((REPO_ROOT / SVM).read_text(), SVM)
    found, _ = gate.regions.locate(text)
    lines = text.splitlines()
    assert found and case["regions"] == {}
    for r in found:
        body = lines[r.start + 1:r.end]
        assert body and not any(ln.strip().startswith("#") or not ln.strip() for ln in body)


WRONG_LABELS = textwrap.dedent('''
    CASES = [
        dict(id="labelled-variant-but-wrong", kind="variant", part="1.vi",
             regions={"Problem_1/svm_tf.py:circle_phi": "phi = np.asarray(x, dtype=np.float32)"},
             why="the identity: not separable, so not a valid variant"),
        dict(id="labelled-mutant-but-right", kind="mutant", part="1.vi",
             regions={"Problem_1/svm_tf.py:inner_circle_phi": """
    x = np.asarray(x, dtype=np.float32)
    phi = np.concatenate([x, np.sum(np.square(x), axis=1, keepdims=True)], axis=1)
    """}, why="the reference's own features: nothing to catch"),
    ]
''')


@pytest.mark.timeout(900)  # two gate runs of Problem 1: past pyproject's 300 s on 2 loaded cores
def test_the_gate_reports_wrong_labels_and_its_test_selection_changes_nothing(tmp_path):
    cases = tmp_path / "wrong_cases.py"
    cases.write_text(WRONG_LABELS)
    runs = {}
    for mode in ("selected", "rerun-all"):
        out = tmp_path / f"{mode}.json"
        extra = ["--rerun-all"] if mode == "rerun-all" else []
        # (the self-check's agreement is test_gate_ci_subset_passes's: not run twice more here)
        proc = run_gate("-p", "1", "--cases-file", str(cases), "-o", str(out), "--no-selfcheck", *extra)
        assert proc.returncode == 1, proc.stdout[-3000:] + proc.stderr[-3000:]
        assert proc.stdout.count("WRONG") == 2, proc.stdout[-3000:]
        runs[mode] = json.loads(out.read_text())
    sel, full = runs["selected"], runs["rerun-all"]
    for a, b in zip(sel["cases"], full["cases"]):
        assert a["points"] == b["points"], (a["id"], a["points"], b["points"])
        assert not a["ok"] and set(a["rerun"]) < set(b["rerun"])
    # Only the tests that reach part 1.vi's code (or the whole file) were rerun.
    for nodeid in sel["cases"][0]["rerun"]:
        reaches = sel["tests"][nodeid]["reaches"]
        assert any(part in ("1.vi", None) for _, _, part in reaches), (nodeid, reaches)


@pytest.mark.timeout(1500)  # the subset's own run takes several minutes on 2 loaded cores
def test_gate_ci_subset_passes():
    """The representative subset: per handout part its first variant and first mutant, and the
    cases marked ci=True (regions without their comments). `python dev/gate.py` runs the whole
    list (every variant and mistake), as instructors do after changing a graded test."""
    # -j 2: two problems at once (each with a student user of its own, as root): 1.7x faster on 2 cores
    proc = run_gate("--ci", "-j", "2", timeout=1500)
    assert proc.returncode == 0, proc.stdout[-6000:] + proc.stderr[-3000:]
    assert "wrong verdicts" in proc.stdout and " 0 wrong verdicts" in proc.stdout
    assert " 0 message faults" in proc.stdout, proc.stdout[-3000:]


def test_the_docs_count_the_cases_the_lists_hold():
    """docs/authoring.md's table of cases per problem, its whole-list count and its count of
    cases without comments are the lists' own (they drifted when cases were added)."""
    import re
    text = (REPO_ROOT / "docs" / "authoring.md").read_text(encoding="utf-8")
    every = gate.all_cases(gate.PROBLEMS)
    for problem in gate.PROBLEMS:
        mine = [c for c in every if c["problem"] == problem]
        v, m = (sum(c["kind"] == kind for c in mine) for kind in ("variant", "mutant"))
        assert f"| {problem} | {v} | {m} | {v + m} |" in text, \
            f"docs/authoring.md: Problem {problem} has {v} variants and {m} mutants ({v + m} cases)"
    assert f"# the whole list: {len(every)} cases" in text, f"docs/authoring.md: the gate has {len(every)} cases"
    bare = " + ".join(str(sum(c["problem"] == p and c.get("comments") == "none" for c in every))
                      for p in gate.PROBLEMS)
    assert re.search(rf"Of these, {re.escape(bare)} are the `comments=\"none\"` cases", text), \
        f"docs/authoring.md: {bare} cases without comments"
