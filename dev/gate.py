"""Mutation / variant gate: grade submissions built from the reference with regions replaced.

    python dev/gate.py                       # every case of every problem
    python dev/gate.py -p 1                  # Problem 1's cases (-p 1,3: Problems 1 and 3)
    python dev/gate.py --case p1-loss-no-lam --case p1-call-tf-sign
    python dev/gate.py --ci                  # the CI subset: per part its first variant and mutant,
                                             # and the cases marked ci=True
    python dev/gate.py --cases-file my_cases.py -p 1   # cases from another file
    python dev/gate.py -o gate.json --keep-dir /tmp/gate   # the table as JSON; keep the case kits
    python dev/gate.py -j 2                  # two problems at once (as root: grader-student and
                                             # grader-student2 run their workers)

The cases live in dev/cases/gate_p1.py, gate_p2.py, gate_p3.py (``CASES = [dict(id=, kind=,
part=, regions={"FILE:WHERE": body}, why=)]``). For each case the gate writes a kit root (a copy
of the reference's Problem folder with the case's regions replaced) and grades it with the
pointed tests of its problem (no e2e, no slow tests). Verdicts:

    variant: full marks in every pointed part;
    mutant:  loses points in its own part, full marks in every other pointed part.

It prints a table (case, kind, part, per-part points, verdict) and exits 1 on any wrong verdict.

How it stays fast: one pytest process per problem grades the reference and then every case
(no TensorFlow start-up, no collection per case), and runs per case only the tests that can
see the case's code. Which those are is measured, not guessed: while grading the reference,
grader/run.py logs which submission code each test (with its fixtures) reaches, as
(file, part) for kit.load_part modules and (file, whole) for kit.load / kit.make_problem_dir.
A test that reaches only load_part modules of parts the case does not touch imports a file
identical to the reference (load_part takes every other region from the reference, and the
case changes nothing outside its regions), so it gets the reference's outcome; such tests are
not rerun and count with the reference's result. Every other test of the case reruns. A test
that reads submission code some other way must do so through kit (the log is then complete).
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:  # run as a script: the grader package is beside dev/
    sys.path.insert(0, str(REPO_ROOT))
from grader import feedback, layout, regions, source  # noqa: E402
from grader.sandbox import limits  # noqa: E402
from grader.layout import part_of_label  # noqa: E402

CASES_DIR = REPO_ROOT / "dev" / "cases"
PROBLEMS = (1, 2, 3)
STUDENT_USERS = ("grader-student", "grader-student2")  # grader/autograder/add_student_user.sh makes them


# ---- cases -----------------------------------------------------------------------------------

class CaseError(ValueError):
    pass


def load_cases(path: Path) -> list[dict]:
    spec = importlib.util.spec_from_file_location(f"gate_cases_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return list(module.CASES)


def all_cases(problems, cases_file=None) -> list[dict]:
    cases = []
    for n in problems:
        path = Path(cases_file) if cases_file else CASES_DIR / f"gate_p{n}.py"
        if path.is_file():
            cases += [dict(c, problem=n) for c in load_cases(path)
                      if not cases_file or str(c.get("part", "")).startswith(f"{n}.")]
    return cases


def strip_region_comments(text: str, rel: str) -> str:
    """The file with every comment line and blank line inside its regions deleted (the hints and
    the part labels), as students do when they write their code."""
    lines = source.lines(text)
    drop = {k for r in regions.locate(text)[0] for k in range(r.start + 1, r.end)
            if not lines[k].strip() or lines[k].strip().startswith("#")}
    return "\n".join(ln for k, ln in enumerate(lines) if k not in drop) + ("\n" if text.endswith("\n") else "")


def without_comments(cases: list[dict], case_id: str) -> dict:
    """A copy of the case `case_id` with every region's comments deleted (comments="none")."""
    case = next(c for c in cases if c["id"] == case_id)
    return dict(case, id=case_id + "-no-comments", comments="none", ci=False,
                why=case["why"] + " (every region's comments deleted)")


def apply_regions(files: dict[str, str], bodies: dict[str, str]) -> dict[str, str]:
    """files (relative path -> text) with each region's code lines replaced by its body.

    A key is "FILE:WHERE" or "FILE:WHERE@PART" (where two regions of a file share WHERE). The
    region keeps its comment lines (its part label above all: load_part matches by it)."""
    files = dict(files)
    for key, body in bodies.items():
        rel, _, where = key.partition(":")
        where, _, part = where.partition("@")
        if rel not in files:
            raise CaseError(f"region key {key!r}: no file {rel}")
        text = files[rel]
        found = [r for r in regions.find_regions(text, rel) if r.where == where
                 and (not part or part_of_label(r.label) == part)]
        if len(found) != 1:
            raise CaseError(f"region key {key!r}: {len(found)} regions of {rel} match "
                            "(write FILE:WHERE, or FILE:WHERE@PART where WHERE is shared)")
        region, lines = found[0], source.lines(text)
        kept = [ln for ln in lines[region.start + 1:region.end] if ln.strip().startswith("#")]
        new = [(region.indent + ln) if ln.strip() else "" for ln in source.lines(textwrap.dedent(body).strip("\n"))]
        lines[region.start + 1:region.end] = kept + new
        files[rel] = "\n".join(lines) + ("\n" if text.endswith("\n") else "")
    return files


def case_parts(case: dict) -> set[str]:
    """The parts whose regions the case replaces."""
    parts = set()
    for key in case["regions"]:
        rel, _, where = key.partition(":")
        where, _, part = where.partition("@")
        text = (REPO_ROOT / rel).read_text(encoding="utf-8")
        parts |= {part_of_label(r.label) for r in regions.find_regions(text, rel)
                  if r.where == where and (not part or part_of_label(r.label) == part)}
    return parts


def check_case(case: dict) -> None:
    for field in ("id", "kind", "part", "regions"):
        if field not in case:
            raise CaseError(f"case {case.get('id', '?')}: no {field!r}")
    if case["kind"] not in ("variant", "mutant"):
        raise CaseError(f"case {case['id']}: kind must be 'variant' or 'mutant', not {case['kind']!r}")
    if not re.fullmatch(r"\d\.[ivxlc]+", case["part"]):
        raise CaseError(f"case {case['id']}: part must look like '1.ii', not {case['part']!r}")


def write_kit(case: dict, root: Path) -> None:
    """A kit root with the reference's Problem folder of the case, its regions replaced."""
    problem = f"Problem_{case['problem']}"
    src = REPO_ROOT / problem
    (root / problem).mkdir(parents=True, exist_ok=True)
    for f in src.iterdir():
        if f.name == "__pycache__":
            continue
        dst = root / problem / f.name
        if f.suffix in {".py", ".ipynb"}:
            shutil.copy2(f, dst)
        else:  # data, trained models: the reference's, not copied
            dst.symlink_to(f)
    rels = {k.partition(":")[0] for k in case["regions"]}
    if case.get("comments") == "none":  # every region of the problem's files without its comments
        rels |= {layout.rel_path(case["problem"], n) for n in layout.GRADED[case["problem"]]}
    files = {rel: (REPO_ROOT / rel).read_text(encoding="utf-8") for rel in rels}
    for rel, text in apply_regions(files, case["regions"]).items():
        if case.get("comments") == "none":
            text = strip_region_comments(text, rel)
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text, encoding="utf-8")


def ci_subset(cases: list[dict]) -> list[dict]:
    """Per part, the first variant and the first mutant of the list (list order is fixed), and
    the cases marked ci=True (a mechanism of its own, such as regions without comments)."""
    chosen, seen = [], set()
    for c in cases:
        if (c["part"], c["kind"]) not in seen or c.get("ci"):
            seen.add((c["part"], c["kind"]))
            chosen.append(c)
    return chosen


# ---- grading: the pytest plugin (loaded in the grading process with -p gate) ------------------

def pytest_addoption(parser):
    parser.addoption("--gate-plan", default=None, help="(dev/gate.py) JSON list of kit roots to grade")
    parser.addoption("--gate-out", default=None, help="(dev/gate.py) where to write the grades")


def _phase_log(config):
    return config._gate_stack[-1] if getattr(config, "_gate_stack", None) else None


def pytest_configure(config):
    if config.getoption("--gate-plan"):
        config._gate_stack = []


def _pushed(config, target):
    from grader import run
    config._gate_stack.append(target)
    run.ACCESS_LOG = target


def _popped(config):
    from grader import run
    inner = config._gate_stack.pop()
    if config._gate_stack:
        config._gate_stack[-1] |= inner  # a fixture's accesses also count for what set it up
    run.ACCESS_LOG = config._gate_stack[-1] if config._gate_stack else config._gate_global
    return inner


def _hookwrapper(fn):
    import pytest
    return pytest.hookimpl(hookwrapper=True)(fn)


@_hookwrapper
def pytest_fixture_setup(fixturedef, request):
    config = request.config
    if not getattr(config, "_gate_tracking", False):
        yield
        return
    _pushed(config, set())
    try:
        yield
    finally:
        config._gate_fixture_keys.setdefault(id(fixturedef), set()).update(_popped(config))


def _item_keys(item) -> set:
    keys = set(item.config._gate_item_keys.get(item.nodeid, set())) | item.config._gate_global
    for name in item.fixturenames:
        for fd in item._fixtureinfo.name2fixturedefs.get(name, ()):
            keys |= item.config._gate_fixture_keys.get(id(fd), set())
    return keys


def _run(items, session, record_keys):
    from grader import run
    config = session.config
    for i, item in enumerate(items):
        nextitem = items[i + 1] if i + 1 < len(items) else None
        if record_keys:
            target = config._gate_item_keys.setdefault(item.nodeid, set())
            _pushed(config, target)
        try:
            item.ihook.pytest_runtest_protocol(item=item, nextitem=nextitem)
        finally:
            if record_keys:
                _popped(config)
        if session.shouldstop or session.shouldfail:
            break
    run.ACCESS_LOG = config._gate_global if record_keys else None


def pytest_runtestloop(session):
    config = session.config
    plan_path = config.getoption("--gate-plan")
    if not plan_path:
        return None
    from grader import run
    plan = json.loads(Path(plan_path).read_text())
    items = [it for it in session.items if it.get_closest_marker("part")]
    out = {"tests": {it.nodeid: [dict(it.user_properties)["part"], float(dict(it.user_properties)["points"])]
                     for it in items}, "cases": {}}
    # 1. The reference, every pointed test, logging what submission code each test reaches.
    config._gate_tracking = True
    config._gate_item_keys, config._gate_fixture_keys = {}, {}
    config._gate_global = run.ACCESS_LOG = set()  # accesses outside tests and fixtures
    t0 = time.time()
    _reset_kit(config, plan["baseline"])
    _run(items, session, record_keys=True)
    config._gate_tracking = False
    run.ACCESS_LOG = None
    out["baseline"] = {"results": _outcomes(config), "seconds": time.time() - t0}
    keys = {it.nodeid: sorted(map(list, _item_keys(it)), key=str) for it in items}
    out["keys"] = keys
    # 2. Each case: only the tests that reach the case's code.
    for case in plan["cases"]:
        touched = {(case["problem"], rel_name, part) for rel_name, part in case["touched"]}
        affected = [it for it in items if plan.get("rerun_all") or any(
            (p, n, part) in touched or (part is None and any(t[:2] == (p, n) for t in touched))
            for p, n, part in map(tuple, keys[it.nodeid]))]
        t0 = time.time()
        _reset_kit(config, case["root"])
        _run(affected, session, record_keys=False)
        out["cases"][case["id"]] = {"results": _outcomes(config), "rerun": [it.nodeid for it in affected],
                                    "seconds": time.time() - t0, "notes": dict(run.NOTES)}
    Path(config.getoption("--gate-out")).write_text(json.dumps(out, indent=1))
    return True


def _reset_kit(config, root):
    from grader import loading, run
    from grader.sandbox import client
    client.stop_all()  # a case's workers run its own files: never reuse another kit root's
    run.set_kit_root(root)
    loading.clear()
    run.NOTES.clear()
    config._part_results.clear()


def _outcomes(config):
    return {nodeid: {"outcome": rec["outcome"], "message": rec["message"][:1500]}
            for nodeid, rec in config._part_results.items()}


# ---- the driver --------------------------------------------------------------------------------

def grade_problem(problem: int, cases: list[dict], work: Path, timeout: int, rerun_all=False,
                  user: str | None = None) -> dict:
    """Grade the reference and the cases of one problem in one pytest process (its workers run
    as `user`, when given: problems graded at once each need a student user of their own)."""
    baseline = work / "baseline"
    write_kit({"problem": problem, "regions": {}}, baseline)
    plan = {"baseline": str(baseline), "cases": [], "rerun_all": rerun_all}
    for case in cases:
        root = work / "cases" / case["id"]
        write_kit(case, root)
        touched = set()
        for key in case["regions"]:
            name = Path(key.partition(":")[0]).stem
            touched |= {(name, part) for part in case_parts({"regions": {key: ""}})}
        if case.get("comments") == "none":  # every region of every graded file changed
            for name in layout.GRADED[problem]:
                rel = layout.rel_path(problem, name)
                touched |= {(name, part_of_label(r.label))
                            for r in regions.find_regions((REPO_ROOT / rel).read_text(encoding="utf-8"), rel)}
        plan["cases"].append({"id": case["id"], "root": str(root), "problem": problem,
                              "touched": sorted(touched)})
    plan_path, out_path = work / f"plan_p{problem}.json", work / f"out_p{problem}.json"
    plan_path.write_text(json.dumps(plan))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO_ROOT), os.environ.get("PYTHONPATH", "")]))
    if user:
        env["KIT_SANDBOX_USER"] = user
    cmd = [sys.executable, "-m", "pytest", f"tests/problem_{problem}", "-m", "part and not slow and not e2e",
           "-p", "dev.gate", f"--gate-plan={plan_path}", f"--gate-out={out_path}", "-qq", "--no-header",
           # a wall-time net for the trusted process; the code under test has its CPU-time limits
           f"--timeout={limits.WALL_FACTOR * timeout:.0f}", "-p", "no:randomly"]
    proc = subprocess.run(cmd, cwd=REPO_ROOT, env=env, capture_output=True, text=True)
    if not out_path.is_file():
        raise SystemExit(f"gate: grading Problem {problem} did not finish (exit {proc.returncode}):\n"
                         f"{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}")
    return json.loads(out_path.read_text())


def part_points(out: dict, results: dict) -> dict:
    """{part: [got, of]} from the per-test results, tests not rerun counting as the reference's."""
    points = {}
    base = out["baseline"]["results"]
    for nodeid, (part, pts) in out["tests"].items():
        rec = results.get(nodeid) or base.get(nodeid, {"outcome": "failed"})
        if rec["outcome"] == "skipped":
            continue
        row = points.setdefault(part, [0.0, 0.0])
        row[1] += pts
        row[0] += pts if rec["outcome"] == "passed" else 0.0
    return points


def verdict(case: dict, points: dict) -> tuple[bool, str]:
    full = {p for p, (got, of) in points.items() if got == of}
    lost = sorted(set(points) - full)
    if case["kind"] == "variant":
        return (not lost, "full marks" if not lost else f"loses points in {', '.join(lost)}")
    own, others = case["part"] in lost, [p for p in lost if p != case["part"]]
    if own and not others:
        return True, f"loses points in {case['part']} only"
    if not own:
        return False, f"keeps full marks in {case['part']}" + (f", loses in {', '.join(others)}" if others else "")
    return False, f"also loses points in {', '.join(others)}"


# ---- agreement: the shipped self-check of each case --------------------------------------------

SELFCHECK_TIMEOUT = 300  # s per case: a self-check that hangs counts as failed


def selfcheck_trees(problem: int, cases: list[dict], work: Path) -> list[dict]:
    """Per case (and the reference, first), a student's kit: the starter (make-starter) with
    the case's graded files of its problem in place of the stubs."""
    from grader.commands import make_starter
    starter = work / "starter"
    if not starter.is_dir():
        make_starter.write_starter(starter)
    plan = []
    for case in [{"id": "reference", "part": None, "problem": problem}] + cases:
        src = work / f"p{problem}" / ("baseline" if case["id"] == "reference" else f"cases/{case['id']}")
        tree = work / f"p{problem}" / "selfcheck" / case["id"]
        shutil.copytree(starter, tree, symlinks=True, dirs_exist_ok=True)
        for name in layout.GRADED[problem]:
            rel = layout.rel_path(problem, name)
            shutil.copy2(src / rel, tree / rel)
        plan.append({"id": case["id"], "tree": str(tree), "problem": problem, "part": case["part"]})
    return plan


def selfcheck_problem(problem: int, cases: list[dict], work: Path) -> dict:
    """{case id: {part: {"passed": n, "failed": n}}}: the self-check (`python check.py PART`,
    in the student's own process) of each case's part, and of every part for the reference.
    One driver imports TensorFlow once and forks a child per case."""
    plan = selfcheck_trees(problem, cases, work)
    plan_path, out_path = work / f"selfcheck_p{problem}.json", work / f"selfcheck_out_p{problem}.json"
    plan_path.write_text(json.dumps(plan))
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTEST_", "KIT_SANDBOX"))}
    env.update(KIT_DATASETS=str(layout.datasets_dir()), KIT_SELF_CHECK="1")
    proc = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--selfcheck-driver",
                           str(plan_path), str(out_path)], cwd=work, env=env, capture_output=True, text=True)
    if not out_path.is_file():
        raise SystemExit(f"gate: the self-checks of Problem {problem} did not finish (exit "
                         f"{proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    return json.loads(out_path.read_text())


class _PartOutcomes:
    """A pytest plugin: passed and failed checks per part marker."""

    def __init__(self):
        self.parts = {}

    def pytest_runtest_logreport(self, report):
        part = dict(report.user_properties).get("selfcheck_part")
        if part and (report.when == "call" or report.failed):  # a failed set-up counts too
            row = self.parts.setdefault(part, {"passed": 0, "failed": 0})
            row["passed" if report.passed else "failed"] += 1

    def pytest_runtest_setup(self, item):
        mark = item.get_closest_marker("part")
        if mark and mark.args:
            item.user_properties.append(("selfcheck_part", mark.args[0]))


def selfcheck_driver(plan_path: str, out_path: str) -> None:
    """(--selfcheck-driver) Import the libraries once, then run each case's self-check in a
    forked child (a fork after importing TensorFlow, before any op runs, is safe)."""
    import signal
    import warnings
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    import numpy  # noqa: F401
    import pytest
    import tensorflow  # noqa: F401
    for name in ("keras", "matplotlib.pyplot", "sklearn.svm", "skimage.feature", "PIL.Image", "gymnasium"):
        try:
            __import__(name)
        except ImportError:
            pass
    sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() not in (REPO_ROOT, REPO_ROOT / "dev")]
    results = {}
    for entry in json.loads(Path(plan_path).read_text()):
        result = Path(entry["tree"]) / ".selfcheck.json"
        pid = os.fork()
        if pid == 0:
            code = 1
            try:
                os.chdir(entry["tree"])
                sys.path[:0] = [entry["tree"], str(Path(entry["tree"]) / "tests")]
                outcomes = _PartOutcomes()
                part = entry["part"] or str(entry["problem"])
                with open(os.devnull, "w") as null:
                    os.dup2(null.fileno(), 1)
                    pytest.main([f"tests/problem_{entry['problem']}", "-q", "-p", "no:cacheprovider",
                                 f"--part={part}", "-p", "no:randomly"], plugins=[outcomes])
                result.write_text(json.dumps(outcomes.parts))
                code = 0
            finally:
                os._exit(code)
        deadline = time.monotonic() + SELFCHECK_TIMEOUT
        while True:
            done, _ = os.waitpid(pid, os.WNOHANG)
            if done:
                break
            if time.monotonic() > deadline:
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
                break
            time.sleep(0.1)
        try:
            results[entry["id"]] = json.loads(result.read_text())
        except (OSError, ValueError):
            results[entry["id"]] = {entry["part"] or str(entry["problem"]): {"passed": 0, "failed": 1}}
    Path(out_path).write_text(json.dumps(results))


def agreement(case: dict, graded_ok: bool, points: dict, checked: dict) -> str | None:
    """Where the self-check and the grader disagree on a case, what: a mutant that loses
    points in grading but passes its part's self-check, or a variant the self-check fails."""
    row = checked.get(case["part"], {"passed": 0, "failed": 0})
    if case["kind"] == "mutant" and points.get(case["part"], [1, 1])[0] < points.get(case["part"], [1, 1])[1] \
            and not row["failed"]:
        return f"the grader docks it, its self-check passes ({row['passed']} checks)"
    if case["kind"] == "variant" and row["failed"]:
        return f"its self-check fails ({row['failed']} of {row['failed'] + row['passed']} checks)"
    return None


PROG, NAME = "python dev/gate.py", "gate"   # usage line, error prefix


def parse_args(argv=None):
    from grader import cli
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    parser.add_argument("-p", "--problems", default=None, metavar="1,2,3",
                        help="only these problems' cases, e.g. 1,3 (default: every problem)")
    parser.add_argument("--problem", type=int, action="append", choices=PROBLEMS, dest="problem_old",
                        help=argparse.SUPPRESS)  # the old spelling, repeatable: still read, as -p
    parser.add_argument("--case", action="append", help="only the case with this id (repeatable)")
    parser.add_argument("--ci", action="store_true", help="the CI subset: per part its first variant and mutant")
    parser.add_argument("--cases-file", metavar="FILE", help="read CASES from this file instead of dev/cases/gate_pN.py")
    parser.add_argument("--timeout", type=int, default=120, metavar="S",
                        help="seconds per test (default: %(default)s; wall cap 3x, as the grader's limits)")
    parser.add_argument("-o", "--out", metavar="FILE", help="also write the table as JSON to this file")
    parser.add_argument("--keep-dir", metavar="DIR", help="write the case kit roots here and keep them (for debugging)")
    parser.add_argument("--rerun-all", action="store_true",
                        help="rerun every pointed test for every case (checks the test selection)")
    parser.add_argument("--no-selfcheck", action="store_true",
                        help="grade only (skip the agreement with the starter's self-check)")
    parser.add_argument("-j", "--jobs", type=int, default=1, metavar="N",
                        help="grade up to N problems at once, each with a student user of its own "
                             "(grader-student, grader-student2; default: %(default)s)")
    parser.add_argument("--selfcheck-driver", nargs=2, help=argparse.SUPPRESS)
    cli.moved(parser, "--json", NAME, "--json FILE is now -o/--out FILE")
    cli.moved(parser, "--keep", NAME, "--keep DIR is now --keep-dir DIR")
    args = parser.parse_args(argv)
    chosen = set(cli.problem_list(parser, args.problems)) if args.problems else set()
    chosen |= set(args.problem_old or ())
    args.problems = sorted(chosen) or list(PROBLEMS)
    return args


def job_users(jobs: int) -> list[str | None]:
    """A student user per job: problems graded at once must not share one (each grading locks
    its user). Without root or a second user, one job."""
    from grader.sandbox import accounts
    if jobs <= 1 or accounts.sandbox_user() is None:
        return [None]
    import pwd
    users = []
    for name in [os.environ.get("KIT_SANDBOX_USER", accounts.STUDENT_USER), *STUDENT_USERS]:
        try:
            if name not in users and pwd.getpwnam(name):
                users.append(name)
        except KeyError:
            pass
    return users[:jobs] or [None]


def grade_problems(problems, cases, work: Path, args) -> dict:
    """{problem: (graded, self-checked)}: each problem's grading and self-check, up to --jobs
    problems at once (each in processes of their own; the reports print in problem order)."""
    from concurrent.futures import ThreadPoolExecutor
    from queue import Queue

    users = Queue()
    for user in job_users(args.jobs):
        users.put(user)

    def one(problem):
        mine = [c for c in cases if c["problem"] == problem]
        user = users.get()
        try:
            out = grade_problem(problem, mine, work / f"p{problem}", args.timeout, args.rerun_all, user)
            checks = {} if args.no_selfcheck else selfcheck_problem(problem, mine, work)
        finally:
            users.put(user)
        return out, checks

    todo = [p for p in problems if any(c["problem"] == p for c in cases)]
    todo.sort(key=lambda p: p != 2)  # the longest first: the others fill the job beside it
    if not args.no_selfcheck:  # one starter for every self-check, written before they start
        from grader.commands import make_starter
        make_starter.write_starter(work / "starter")
    with ThreadPoolExecutor(max_workers=users.qsize()) as pool:
        futures = {p: pool.submit(one, p) for p in todo}
    return {p: f.result() for p, f in futures.items()}


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.selfcheck_driver:
        selfcheck_driver(*args.selfcheck_driver)
        return 0
    problems = args.problems
    try:
        cases = all_cases(problems, args.cases_file)
        for c in cases:
            check_case(c)
        ids = [c["id"] for c in cases]
        dupes = sorted({i for i in ids if ids.count(i) > 1})
        if dupes:
            raise CaseError(f"duplicate case ids: {', '.join(dupes)}")
        if args.case:
            unknown = sorted(set(args.case) - set(ids))
            if unknown:
                raise CaseError(f"no such case: {', '.join(unknown)}")
            cases = [c for c in cases if c["id"] in args.case]
        if args.ci:
            cases = ci_subset(cases)
        for c in cases:
            apply_regions({k.partition(":")[0]: (REPO_ROOT / k.partition(":")[0]).read_text()
                           for k in c["regions"]}, c["regions"])
    except (CaseError, OSError) as exc:
        print(f"gate: {exc}", file=sys.stderr)
        return 2
    if not cases:
        print("gate: no cases to run", file=sys.stderr)
        return 2
    work = Path(args.keep_dir).resolve() if args.keep_dir else Path(tempfile.mkdtemp(prefix="gate-"))
    work.mkdir(parents=True, exist_ok=True)
    os.chmod(work, 0o700)  # the case kits are the reference with a region changed: the grader's only
    rows, tests, wrong, t_start = [], {}, 0, time.time()
    disagree, faults = [], []
    try:
        graded = grade_problems(problems, cases, work, args)
        for problem in problems:
            mine = [c for c in cases if c["problem"] == problem]
            if not mine:
                continue
            out, checks = graded[problem]
            failing = {p: r for p, r in checks.get("reference", {}).items() if r["failed"]}
            if failing:
                print(f"gate: the reference fails its own self-check in {sorted(failing)}; fix that first",
                      file=sys.stderr)
                return 2
            base = part_points(out, out["baseline"]["results"])
            bad_base = {p: v for p, v in base.items() if v[0] != v[1]}
            if bad_base:
                failed = [n for n, r in out["baseline"]["results"].items() if r["outcome"] == "failed"]
                print(f"gate: the reference loses points in Problem {problem} ({bad_base}); fix that first:\n  "
                      + "\n  ".join(failed), file=sys.stderr)
                return 2
            parts = sorted(base, key=layout.part_key)
            tests.update({n: {"part": pp[0], "points": pp[1], "reaches": out["keys"][n]}
                          for n, pp in out["tests"].items()})
            print(f"\nProblem {problem}: reference graded in {out['baseline']['seconds']:.0f} s "
                  f"({len(out['tests'])} pointed tests)")
            print(f"{'case':<34}{'kind':<9}{'part':<7}" + "".join(f"{p:>10}" for p in parts)
                  + f"{'rerun':>7}{'s':>6}  verdict")
            for case in mine:
                res = out["cases"][case["id"]]
                points = part_points(out, res["results"])
                ok, why = verdict(case, points)
                wrong += not ok
                apart = None if args.no_selfcheck else agreement(case, ok, points, checks.get(case["id"], {}))
                if apart:
                    disagree.append((case, apart))
                rows.append({"id": case["id"], "kind": case["kind"], "part": case["part"], "ok": ok,
                             "verdict": why, "points": points, "rerun": res["rerun"],
                             "seconds": res["seconds"], "why": case.get("why", "")})
                print(f"{case['id'][:33]:<34}{case['kind']:<9}{case['part']:<7}"
                      + "".join(f"{points[p][0]:>5g}/{points[p][1]:<4g}" for p in parts)
                      + f"{len(res['rerun']):>7}{res['seconds']:>6.0f}  {'ok' if ok else 'WRONG'}: {why}")
                for nodeid, r in res["results"].items():  # what a student would be shown
                    if r["outcome"] == "failed":
                        shown = r["message"].replace(str(REPO_ROOT), "<kit>").replace(str(work), "<grading>")
                        faults += [(case["id"], nodeid.split("::")[-1], f)
                                   for f in feedback.message_faults(shown, [work])]
                if not ok:
                    for nodeid, r in res["results"].items():
                        if r["outcome"] == "failed":
                            first = r["message"].strip().splitlines()[:2]
                            print(f"      {nodeid.split('::')[-1]}: {' / '.join(first)[:160]}")
                for note in res["notes"].values():
                    print(f"      note: {note}")
    finally:
        if not args.keep_dir:
            shutil.rmtree(work, ignore_errors=True)
    if not args.no_selfcheck:
        print("\nThe self-check and the grader, part by part (mutants the grader docks that the "
              "self-check passes; variants the self-check fails):")
        for part in sorted({c["part"] for c in cases}, key=layout.part_key):
            mine = [(c, why) for c, why in disagree if c["part"] == part]
            n = sum(c["part"] == part for c in cases)
            print(f"  {part:<7}{n:>3} cases  " + ("agree" if not mine else
                  "; ".join(f"{c['id']} ({c['kind']}): {why}" for c, why in mine)))
        for row in rows:
            row["selfcheck"] = next((why for c, why in disagree if c["id"] == row["id"]), "agrees")
    if faults:
        print("\nFailure messages that break the rules of what a student is shown "
              "(grader.feedback.message_faults):")
        for case_id, test, fault in faults:
            print(f"  {case_id} {test}: {fault}")
    print(f"\n{len(rows)} cases, {wrong} wrong verdicts, {len(disagree)} disagreements with the "
          f"self-check, {len(faults)} message faults, {time.time() - t_start:.0f} s")
    if args.out:
        Path(args.out).write_text(json.dumps({"cases": rows, "tests": tests}, indent=1))
    return 1 if wrong or disagree or faults else 0


if __name__ == "__main__":
    sys.exit(main())
