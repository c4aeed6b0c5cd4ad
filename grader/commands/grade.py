"""Grade one submission: the one grading command for graders.

    python -m grader grade SUBMISSION [--out results.json] [--problems 1,2,3]
                          [--time-limit-per-problem S] [--total-time-limit S]
                          [--gradescope-json FILE]

SUBMISSION is a folder or a .zip holding the student's graded files in any of these layouts:
the kit's own (Problem_1/svm_tf.py, ...), loose files (svm_tf.py, A2C.py, ..., placed into
Problem_N/ by name), or either of those nested up to three folders deep (a zip with extra top
folders); Problem folders and file names as students spell them (problem 1/, SVM_tf.py), each
such find named in a note. Only the graded files are taken; the given files always come from
this repository. A graded file that is missing gives zero for its parts, saying so.

Each problem's tests (tests/problem_N, only the tests that carry a part or an end-to-end
check) run in their own pytest process with a wall-time limit per test, per problem and for
the whole grading; a process that is killed or dies gives zero to the test it was running
and the rest of the problem is run again without it.

The pytest process is trusted: it holds the reference solution, the grader-only tests and the
results, and never runs the student's code. That code runs only in worker processes the tests
start (grader/sandbox: one per handout part, fresh, with the submission's regions of that part
and the reference's regions of the other parts only), which return values, never verdicts. When
this command runs as root and the user 'grader-student' exists, the workers run as that user,
which cannot read the repository's reference, tests or tools, or this command's work folder;
everywhere they get limits on memory, CPU time, file size and wall time (a time budget per part),
and an audit-hook guard (no processes, signals, sockets, or files outside their own folder).

A missing data set is an error of the grader's setup: the command stops before grading
(exit status 3, results file with "setup_error"), so the maximum score is the same on
every machine. A pointed test that skips counts as failed, for the same reason.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
try:
    import resource
except ImportError:  # Windows
    sys.exit("grade.py grades on Linux or macOS (it runs the student's code in worker processes "
             "with POSIX limits); on Windows use WSL or Gradescope")
import tempfile
import threading
import time
import zipfile
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
if str(REPO_ROOT) not in sys.path:  # run as a file: the grader package is two folders up
    sys.path.insert(0, str(REPO_ROOT))
from grader import layout, results as results_doc  # noqa: E402
from grader.layout import DATA, GRADED, datasets_dir  # noqa: E402
from grader.pipes import CappedReader  # noqa: E402
from grader.results import SCHEMA, merge, problem_of as _problem_of, to_gradescope, write_json  # noqa: E402
from grader.sandbox import policy  # noqa: E402

SELECT = "part or e2e"          # only tests that carry points or are end-to-end checks
STUDENT_USER = policy.STUDENT_USER

DEFAULTS = dict(per_test=240.0, per_problem=600.0, total=1500.0, memory_gb=8.0,
                file_size_mb=512, processes=1024, output_kb=256)
MAX_ATTEMPTS = 4                 # runs of one problem's tests (1 + restarts after a kill)
MAX_FILE_BYTES = 5 * 2**20       # a graded .py file larger than this is not taken
MAX_UNZIPPED_BYTES = 500 * 2**20
MAX_ZIP_MEMBERS = 20000
MAX_DEPTH = 3                    # folders a submission's kit layout may be nested in (a zip's top folder, ...)
PROBLEM_FOLDER = re.compile(r"problem[ _-]?(\d+)", re.IGNORECASE)


class SetupError(Exception):
    """The grader's machine is not ready to grade (data set missing, tests do not collect)."""


class SubmissionError(Exception):
    """The submission cannot be read at all (not a folder, not a zip)."""


# --------------------------------------------------------------------------- setup checks
def check_setup(problems) -> None:
    missing = [str(datasets_dir() / rel) for p in problems for rel in DATA[p]
               if not (datasets_dir() / rel).exists()]
    if missing:
        raise SetupError(
            "grader setup: data set(s) missing: " + ", ".join(missing) + ". Put the course data "
            "there (or set KIT_DATASETS to the folder holding P1_pedestrians/ and "
            "P2_cats_and_dogs/); grading never skips a test for missing data.")
    for p in problems:
        if not (REPO_ROOT / "tests" / f"problem_{p}").is_dir():
            raise SetupError(f"grader setup: tests/problem_{p} is missing from {REPO_ROOT}")


def _warn_of_other_copies(user) -> None:
    """--check-setup: other copies of the reference the student user could read while it runs a
    submission (a second checkout, other students' submissions). Not an error: the machine is
    the grader's to arrange, and the fix is a chmod."""
    copies, stopped = policy.readable_reference_copies(user)
    for root, paths in policy.copy_roots(copies).items():
        files = [os.path.relpath(c, root) for c in paths]
        print(f"grade.py: warning: the student user '{user.pw_name}' can read a copy of the reference in "
              f"{root} ({', '.join(files[:3])}{', ...' if len(files) > 3 else ''}): a submission's code could "
              f"read it while it is graded. Close it (chmod -R o-rwx {root}) or move it where that user "
              "cannot reach.", file=sys.stderr)
    if stopped:
        print(f"grade.py: warning: the look for other copies of the reference stopped at {stopped} "
              "(out of time); the rest of the disk was not searched.", file=sys.stderr)


# --------------------------------------------------------------------------- discovery
def _safe_extract(zip_path: Path, dest: Path) -> list[str]:
    """Unpack the submission's zip; returns the members dropped for safety (absolute paths,
    climbing out with .., links). A zip that cannot be unpacked (a file and a folder of one
    name, a name too long for the file system, a damaged member) is the submission's error."""
    try:
        archive = zipfile.ZipFile(zip_path)
    except (zipfile.BadZipFile, OSError, ValueError, EOFError, NotImplementedError, RuntimeError) as exc:
        raise SubmissionError(f"{zip_path.name} is not a readable zip file ({exc})") from None
    with archive:
        members = archive.infolist()
        if len(members) > MAX_ZIP_MEMBERS:
            raise SubmissionError(f"{zip_path.name} holds {len(members)} files (more than {MAX_ZIP_MEMBERS})")
        if sum(m.file_size for m in members) > MAX_UNZIPPED_BYTES:
            raise SubmissionError(f"{zip_path.name} unpacks to more than {MAX_UNZIPPED_BYTES >> 20} MB")
        dest.mkdir(parents=True, exist_ok=True)
        dropped = []
        for m in members:
            name = m.filename.replace("\\", "/")
            parts = [p for p in name.split("/") if p not in ("", ".")]
            is_link = (m.external_attr >> 16) & 0o170000 == 0o120000
            if not parts or ".." in parts or name.startswith("/") or is_link or "\0" in name:
                dropped.append(name)          # no absolute paths, no climbing out, no links
                continue
            target = dest.joinpath(*parts)
            shown = name if len(name) <= 80 else name[:60] + "..." + name[-17:]
            try:
                if m.is_dir():
                    target.mkdir(parents=True, exist_ok=True)
                    continue
                target.parent.mkdir(parents=True, exist_ok=True)
                with archive.open(m) as src, open(target, "wb") as out:
                    shutil.copyfileobj(src, out)
            except (FileExistsError, NotADirectoryError, IsADirectoryError) as exc:
                raise SubmissionError(f"{zip_path.name} cannot be unpacked: it holds a file and a folder "
                                      f"of the same name ({shown}); make the zip again from your folder") from None
            except OSError as exc:
                if exc.errno == getattr(__import__("errno"), "ENAMETOOLONG", -1):
                    raise SubmissionError(f"{zip_path.name} cannot be unpacked: the name {shown} is too "
                                          "long for a file system (at most 255 characters a name)") from None
                raise SubmissionError(f"{zip_path.name} cannot be unpacked: {shown} ({exc.strerror or exc})") from None
            except (zipfile.BadZipFile, RuntimeError, NotImplementedError, ValueError, EOFError) as exc:
                raise SubmissionError(f"{zip_path.name} cannot be unpacked: {shown} is damaged or "
                                      f"encrypted ({exc})") from None
        return dropped


def _ignored(path: Path) -> bool:
    return path.name.startswith((".", "__MACOSX", "__pycache__"))


def problem_of_folder(name: str) -> int | None:
    """The problem a folder is for, named as students write it: Problem_1, problem 1, Problem1,
    PROBLEM-1 (any case; "_", "-", a space or nothing before the number); None for others."""
    m = PROBLEM_FOLDER.fullmatch(name)
    return int(m.group(1)) if m else None


def _entries(folder: Path, links: set) -> list[Path]:
    """The folder's entries that discovery may look at: no ignored names, no links (recorded in
    `links`, never followed: a `Problem_1 -> ../../kit/Problem_1` would grade the reference)."""
    try:
        entries = sorted(folder.iterdir())
    except OSError:
        return []
    keep = []
    for p in entries:
        if _ignored(p):
            continue
        if p.is_symlink():
            links.add(p)
        else:
            keep.append(p)
    return keep


def _scan(base: Path, links: set) -> list[tuple[Path, Path, int | None]]:
    """Every .py file that may be a graded one: (file, the folder that plays the kit root, the
    problem of the file's Problem folder or None for a loose file), the kit root at most
    MAX_DEPTH folders below `base`."""
    found, todo = [], [(base, 0)]
    while todo:
        folder, depth = todo.pop(0)
        for p in _entries(folder, links):
            problem = problem_of_folder(p.name) if p.is_dir() else None
            if p.is_file() and p.suffix.lower() == ".py":
                found.append((p, folder, None))
            elif problem is not None:
                found += [(f, folder, problem) for f in _entries(p, links)
                          if f.is_file() and f.suffix.lower() == ".py"]
            elif p.is_dir() and depth < MAX_DEPTH:
                todo.append((p, depth + 1))
    return found


def _choose(base: Path, scanned) -> tuple[dict, list[tuple[int, str]]]:
    """{(problem, name): path} of the graded files, one per file, and (problem, note) on how
    each was found where it was not plainly Problem_N/name.py. Where two files could be one graded file the first by these rules is taken: its kit
    root holds more of the graded files, it is nested less deeply, it is in a Problem folder
    (not loose), its folder is named Problem_N exactly, its name is spelled exactly, then by path."""
    lower = {(p, n.lower()): n for p in GRADED for n in GRADED[p]}
    loose = {n.lower(): (p, n) for p in GRADED for n in GRADED[p]}  # graded names are unique
    cands: dict[tuple, list] = {}
    for path, root, problem in scanned:
        stem = path.name[:-3].lower()
        key = (problem, lower[(problem, stem)]) if (problem, stem) in lower else \
            loose.get(stem) if problem is None else None
        if key is not None:
            cands.setdefault(key, []).append((path, root, problem is not None))
    held: dict[Path, int] = {}
    for key, found in cands.items():
        for root in {r for _, r, _ in found}:
            held[root] = held.get(root, 0) + 1
    why = ("its folder holds more of the graded files", "it is nested less deeply",
           "a file in a Problem folder comes before a loose one", "its folder is named exactly so",
           "its name is spelled exactly so", "it comes first by path")

    def rank(c, key):
        path, root, in_folder = c
        return (-held[root], len(root.relative_to(base).parts), not in_folder,
                path.parent.name != f"Problem_{key[0]}", path.name != f"{key[1]}.py",
                path.relative_to(base).as_posix())

    files, notes = {}, []
    for key in sorted(cands):
        problem, name = key
        rel = f"Problem_{problem}/{name}.py"
        ordered = sorted(cands[key], key=lambda c: rank(c, key))
        path, root, in_folder = ordered[0]
        files[key] = path
        shown = path.relative_to(base).as_posix()
        if len(ordered) > 1:
            first, second = rank(ordered[0], key), rank(ordered[1], key)
            reason = why[next(i for i in range(len(first)) if first[i] != second[i])]
            others = ", ".join(c[0].relative_to(base).as_posix() for c in ordered[1:])
            notes.append((problem, f"{rel}: took {shown}, not {others} ({reason})"))
        odd = []
        if not in_folder:
            odd.append("a loose file")
        elif path.parent.name != f"Problem_{problem}":
            odd.append(f"its folder is named {path.parent.name!r}, not Problem_{problem}")
        if path.name != f"{name}.py":
            odd.append(f"its name is spelled {path.name}, not {name}.py")
        depth = len(root.relative_to(base).parts)
        if depth:
            odd.append(f"nested {depth} folder{'s' * (depth > 1)} deep, in {root.relative_to(base).as_posix()}/")
        if odd:
            notes.append((problem, f"{shown} graded as {rel} ({'; '.join(odd)})"))
    return files, notes


def discover(submission: Path, work: Path, problems=GRADED) -> tuple[Path, list[str]]:
    """Lay out a clean kit root under work/kit from the submission; returns (root, notes).

    The root always has Problem_1..3 folders, holding only the graded files found; a missing
    one is left out, so the harness fails its tests by name ("... not found").
    """
    notes = []
    submission = Path(submission)
    if submission.is_file() and (submission.suffix.lower() == ".zip" or zipfile.is_zipfile(submission)):
        base = work / "unpacked"
        dropped = _safe_extract(submission, base)
        if dropped:
            shown = ", ".join(d if len(d) <= 80 else d[:77] + "..." for d in dropped[:10])
            notes.append(f"{len(dropped)} member(s) of {submission.name} were not unpacked (an absolute "
                         f"path, a path out of the zip with .., or a link): {shown}"
                         + (" ..." if len(dropped) > 10 else ""))
    elif submission.is_dir():
        base = submission.resolve()   # the folder named (a link the grader was given is fine)
    elif submission.exists():
        raise SubmissionError(f"{submission.name} is neither a folder nor a .zip file")
    else:
        raise SubmissionError(f"{submission} does not exist")

    links: set = set()
    files, found = _choose(base, _scan(base, links))
    if not files:
        # An upload that is a folder holding one zip (e.g. submission.zip, not unpacked).
        zips = [p for p in base.iterdir() if p.suffix.lower() == ".zip" and p.is_file() and not p.is_symlink()]
        if len(zips) == 1 and base != work / "unpacked":
            notes.append(f"unpacked {zips[0].name}")
            kit, more = discover(zips[0], work, problems)
            return kit, notes + more
    for link in sorted(links):
        notes.append(f"{link.relative_to(base)} is a link (a symlink) and was not followed: only files "
                     "inside the submission are graded")
    notes += [n for problem, n in found if problem in problems]
    kit = work / "kit"
    for problem in GRADED:
        (kit / f"Problem_{problem}").mkdir(parents=True, exist_ok=True)
    for problem in problems:
        for name in GRADED[problem]:
            rel = f"Problem_{problem}/{name}.py"
            path = files.get((problem, name))
            if path is None:
                notes.append(f"{rel} is not in the submission: its parts get zero")
            elif path.stat().st_size > MAX_FILE_BYTES:
                notes.append(f"{rel} is larger than {MAX_FILE_BYTES >> 20} MB and was not graded")
            else:
                _copy_in(path, kit / rel)
        notes += _take_helpers(problem, files, base, kit)
    return kit, notes


def _take_helpers(problem: int, files: dict, base: Path, kit: Path) -> list[str]:
    """Copy the student's own modules (other .py files of the Problem folders the problem's
    graded files were taken from) into the kit root; returns the notes on them. A file named
    like one of the kit's (a student's own utils.py) is not taken: the kit's is used."""
    notes, taken = [], set()
    folders = sorted({p.parent for (n, _), p in files.items() if n == problem and problem_of_folder(p.parent.name)})
    for folder in folders:
        for path in _entries(folder, set()):   # links: already noted by the scan
            name, shown = path.stem, path.relative_to(base).as_posix()
            if not path.is_file() or path.suffix != ".py" or path in files.values():
                continue
            given = next((g for g in layout.GIVEN[problem] if g.lower() == name.lower()), None)
            if given is not None:
                kit_file = REPO_ROOT / layout.rel_path(problem, given)
                if kit_file.is_file() and path.read_bytes() != kit_file.read_bytes():
                    notes.append(f"{shown} is not taken: Problem {problem} has a given file of that name, and "
                                 f"the kit's own {given}.py is used (put your code in a module of another name)")
            elif not layout.is_helper(problem, name) or name in taken:
                continue
            elif path.stat().st_size > MAX_FILE_BYTES:
                notes.append(f"{shown} is larger than {MAX_FILE_BYTES >> 20} MB and was not taken")
            else:
                _copy_in(path, kit / f"Problem_{problem}" / path.name)
                taken.add(name)
                notes.append(f"{shown} taken with Problem_{problem}'s graded files (a module of your own)")
    return notes


def _copy_in(path: Path, dst: Path) -> None:
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))  # no link, even now
    with os.fdopen(fd, "rb") as src, open(dst, "wb") as out:
        shutil.copyfileobj(src, out)


# --------------------------------------------------------------------------- the test list
def _tests_digest(problems=GRADED) -> str:
    h = hashlib.sha256()
    files = sorted((REPO_ROOT / "tests").glob("*.py")) + sorted((REPO_ROOT / "tests").glob("*.toml"))
    for p in problems:
        files += sorted((REPO_ROOT / "tests" / f"problem_{p}").rglob("*.py"))
    files += sorted((REPO_ROOT / "grader").glob("*.py"))  # the plugin and the points it gives
    for f in files:
        h.update(str(f.relative_to(REPO_ROOT)).encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def build_manifest(only: str | None = None, cache_dir: Path | None = None) -> dict:
    """Every graded test of Problems 1-3, from the repository's tests (collected, not run).

    The maximum score comes from this list, never from what happened to run, so it is the
    same on every machine and for every submission (a test that never ran counts as failed).
    `only` is a pytest -k expression (a subset, for the kit's own fast tests).
    """
    digest = _tests_digest(GRADED) + ("" if only is None else
                                      "-k" + hashlib.sha256(only.encode()).hexdigest()[:8])
    cache = (cache_dir or REPO_ROOT / "build" / "grading") / f"manifest-{digest}.json"
    if cache.is_file():
        return json.loads(cache.read_text())
    with tempfile.TemporaryDirectory(prefix="grade-manifest-") as tmp:
        events = Path(tmp) / "events.jsonl"
        cmd = [sys.executable, "-m", "pytest", *[f"tests/problem_{p}" for p in GRADED],
               "--collect-only", "-q", "-m", SELECT, "-p", "grader.events", "--color=no",
               *(["-k", only] if only else [])]
        proc = subprocess.run(cmd, cwd=REPO_ROOT, env=_child_env(Path(tmp), events),
                              capture_output=True, text=True, timeout=600)
        collected = [e for e in _read_events(events)[0] if e["event"] == "collected"]
        if proc.returncode != 0 or not collected:
            raise SetupError("grader setup: the repository's tests do not collect "
                             f"(pytest exit {proc.returncode}):\n{proc.stdout[-3000:]}{proc.stderr[-2000:]}")
    tests = [t for t in collected[-1]["tests"] if t["part"] is not None]
    manifest = {"digest": digest, "only": only, "tests": tests}
    if only is None:
        for p in GRADED:
            if not any(_problem_of(t) == p for t in tests):
                raise SetupError(f"grader setup: no graded test collected for Problem {p}")
    try:
        cache.parent.mkdir(parents=True, exist_ok=True)
        write_json(cache, manifest)
    except OSError:
        pass                                   # a read-only checkout: collect again next time
    return manifest


# --------------------------------------------------------------------------- one problem
def _read_events(path: Path, offset: int = 0) -> tuple[list[dict], int]:
    try:
        with open(path, "rb") as f:
            f.seek(offset)
            data = f.read()
    except OSError:
        return [], offset
    end = data.rfind(b"\n") + 1               # a line still being written waits
    events = []
    for line in data[:end].splitlines():
        try:
            events.append(json.loads(line))
        except ValueError:
            pass
    return events, offset + end


def _child_env(work: Path, events: Path, home: Path | None = None) -> dict:
    """A small, explicit environment: nothing of the grader's own environment leaks in."""
    home = home or work
    env = {
        "PATH": os.environ.get("PATH", "/usr/bin:/bin"), "HOME": str(home),
        "TMPDIR": str(work), "LANG": "C.UTF-8", "LC_ALL": "C.UTF-8",
        "PYTHONPATH": str(REPO_ROOT), "PYTHONDONTWRITEBYTECODE": "1", "PYTHONUNBUFFERED": "1",
        "GRADE_EVENTS": str(events), "KIT_DATASETS": str(datasets_dir()), "KIT_GRADING": "1",
        "MPLBACKEND": "Agg", "SDL_VIDEODRIVER": "dummy", "CUDA_VISIBLE_DEVICES": "",
        "TF_CPP_MIN_LOG_LEVEL": "2",
    }
    return env


def _kill_group(proc) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def _harness_results(path: Path) -> dict:
    """The harness's --results-json, as {nodeid: {"outcome", "message", "points"?}}."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    if isinstance(data, dict) and "tests" in data:
        data = data["tests"]
    if isinstance(data, list):
        data = {r.get("nodeid") or r.get("name"): r for r in data if isinstance(r, dict)}
    return {k: v for k, v in data.items() if isinstance(v, dict) and k}


def _combine(reports: list[dict]) -> tuple[str, str]:
    """Outcome of one test from its setup / call / teardown reports (as the harness does)."""
    outcome, message = None, ""
    for r in reports:
        if r["when"] == "setup" and r["outcome"] != "passed":
            return r["outcome"], r["message"]
        if r["when"] == "call":
            outcome, message = r["outcome"], r["message"]
        if r["when"] == "teardown" and r["outcome"] == "failed":
            return "failed", r["message"]
    return outcome or "failed", message


def _watch(proc, events_path: Path, watch: dict, clock: "_ProblemClock", opts, problem) -> tuple | None:
    """Follow the child's events until it ends or a time limit passes (then kill it).

    Returns None when the child ended by itself, else (kind, reason) with kind "test" (one
    test ran past the per-test limit) or "problem" (the problem's or the whole grading's limit).
    Limits count CPU time, at most the wall time (policy.Clock): a loaded machine does not stop
    correct code, and a hang still stops at WALL_FACTOR times the limit.
    """
    offset, test_wall0, test_cpu0 = 0, None, None
    while True:
        rc = proc.poll()
        new, offset = _read_events(events_path, offset)
        for e in new:
            if e["event"] == "start":
                watch["current"], test_wall0, test_cpu0 = e["nodeid"], time.monotonic(), clock.cpu()
            elif e["event"] == "report":
                watch["reports"].setdefault(e["nodeid"], []).append(e)
                if e["when"] == "teardown":
                    watch["current"] = None
            elif e["event"] == "finished":
                watch["finished"], watch["memory"] = True, e.get("memory_mib", {})
                watch["notes"] += [n for n in e.get("notes") or () if isinstance(n, str) and n not in watch["notes"]]
        if rc is not None:
            return None
        stop = None
        if clock.over_problem():
            stop = ("problem", f"Problem {problem}'s grading was stopped at its time limit ({clock.limit:.0f} s)")
        elif watch["current"] is not None and clock.over(test_wall0, test_cpu0, opts.per_test):
            stop = ("test", f"this test did not finish in {opts.per_test:.0f} s and was stopped "
                    "(an endless loop, or far too slow)")
        if stop:
            _kill_group(proc)
            proc.wait()
            return stop
        time.sleep(0.2)


class _ProblemClock:
    """Time charged to one problem's grading and to its current test: CPU time of the grading
    process and its workers, at most the wall time, with a wall cap (policy.Clock's rule); the
    whole grading's deadline is a hard wall limit."""

    def __init__(self, tag: str, limit: float, hard_deadline: float):
        self.tree, self.limit, self.hard = policy.TaggedCPU(tag), limit, hard_deadline
        self.wall0, self.cpu0 = time.monotonic(), self.tree.total()
        self._cpu, self._at = self.cpu0, 0.0

    def cpu(self) -> float:
        if time.monotonic() - self._at >= 2.0:  # a /proc scan every 2 s is plenty
            self._cpu, self._at = self.tree.total(), time.monotonic()
        return self._cpu

    def over(self, wall0: float, cpu0: float, limit: float) -> bool:
        wall = time.monotonic() - wall0
        if wall <= limit:
            return False
        return wall > policy.Clock.WALL_FACTOR * limit or self.cpu() - cpu0 > limit

    def over_problem(self) -> bool:
        return time.monotonic() >= self.hard or self.over(self.wall0, self.cpu0, self.limit)

    def left(self) -> float:
        """Seconds the problem may still run, as far as the hard limits go."""
        return max(0.0, min(self.hard, self.wall0 + policy.Clock.WALL_FACTOR * self.limit) - time.monotonic())


def run_problem(problem: int, kit: Path, work: Path, tests: list[dict], opts, deadline: float,
                user=None) -> dict:
    """Run one problem's graded tests in a child process (restarted after a kill)."""
    pending = [t["nodeid"] for t in tests]
    done: dict[str, dict] = {}
    started = time.monotonic()
    status, attempts, outputs, memory, notes = "graded", 0, [], {}, []
    # Worker folders live outside the (root-only) work folder, so the worker user can reach them.
    sandbox_base = Path(tempfile.mkdtemp(prefix=f"grade-sandbox-p{problem}-"))
    tag = sandbox_base.name.rsplit("-", 1)[-1] + os.urandom(4).hex()
    policy.own_group(sandbox_base, user)  # passable by this grading's student user only
    # The test process's temporary folder (pytest's tmp_path: a script's kit copy) lies outside
    # the work folder, so that lending its parents to a script's user never opens the work folder.
    scratch = Path(tempfile.mkdtemp(prefix=f"grade-tmp-p{problem}-"))
    clock = _ProblemClock(tag, opts.per_problem, deadline)
    limit = opts.per_problem
    while pending:
        attempts += 1
        run_dir = work / f"p{problem}-run{attempts}"
        run_dir.mkdir()
        home = run_dir / "home"
        home.mkdir()
        events_path, results_path = run_dir / "events.jsonl", run_dir / "results.json"
        args = pending if attempts > 1 or getattr(opts, "only", None) else [f"tests/problem_{problem}", "-m", SELECT]
        cmd = [sys.executable, "-m", "pytest", *args, "-q", "--color=no", "-p", "grader.events",
               "--continue-on-collection-errors",
               # pytest-timeout's wall limit must not come before the watchdog's, which counts CPU
               f"--timeout={policy.Clock.WALL_FACTOR * opts.per_test + 60:.0f}",
               f"--results-json={results_path}"]  # the kit copy's path goes in the environment
        left = clock.left()
        limits = dict(cpu_s=left * (os.cpu_count() or 1) + 60, memory_gb=opts.memory_gb,
                      file_size_mb=opts.file_size_mb, processes=opts.processes)
        try:
            env = _child_env(run_dir, events_path, home)
            # Not on the command line, which every process of the machine may read (/proc/PID/cmdline).
            env["KIT_ROOT_UNDER_TEST"] = str(kit)
            env["KIT_SANDBOX_DENY"] = os.pathsep.join([str(work), str(scratch)])  # nor may the workers read these
            env["TMPDIR"] = str(scratch)
            env["KIT_SANDBOX_ROOT"] = str(sandbox_base)
            env["KIT_SANDBOX_TAG"] = tag
            if getattr(opts, "per_part", None):
                env["KIT_TIME_LIMIT_DEFAULT"] = str(opts.per_part)
            if user is not None:
                env["KIT_SANDBOX_USER"] = user.pw_name
                env["KIT_SANDBOX_LOCKED"] = "1"              # grade() holds the user's lock
                env["KIT_SANDBOX_SWEEP"] = json.dumps(getattr(opts, "sweep", None) or [])
                if os.environ.get("KIT_SANDBOX_SWEEP_KEEP"):
                    env["KIT_SANDBOX_SWEEP_KEEP"] = os.environ["KIT_SANDBOX_SWEEP_KEEP"]
                if not getattr(opts, "sweep", None):
                    del env["KIT_SANDBOX_SWEEP"]
            else:  # the workers run as the user this command said (none: not a default's)
                env["KIT_SANDBOX_USER"] = "-no-student-user-"
            # The pytest process is trusted (it runs no student code): it keeps this user; the
            # workers it starts switch to the unprivileged one.
            proc = subprocess.Popen(cmd, cwd=REPO_ROOT, env=env,
                                    stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                    stderr=subprocess.STDOUT, start_new_session=True,
                                    preexec_fn=policy.limits(limits['cpu_s'], None, limits['memory_gb'], limits['file_size_mb']))
        except OSError as exc:               # the grader's machine, not the submission
            status, reason = "crashed", f"Problem {problem}'s tests could not be started ({exc})"
            break
        output = CappedReader(proc.stdout, opts.output_kb * 1024, opts.output_kb * 1024)
        watch = {"reports": {}, "current": None, "finished": False, "memory": {}, "notes": notes}
        try:
            stop = _watch(proc, events_path, watch, clock, opts, problem)
        except BaseException:                  # Ctrl+C, SIGTERM: never leave the child running
            _kill_group(proc)
            raise
        reports, current, finished = watch["reports"], watch["current"], watch["finished"]
        memory = watch["memory"] or memory
        _kill_group(proc)                      # children it left behind in its group
        if user is not None:                   # every process of the user, every file it left
            policy.kill_user(user.pw_uid)
            policy.remove_user_files(user.pw_uid, getattr(opts, "sweep", None))
        outputs.append(output.text())
        harness = _harness_results(results_path) if finished and stop is None else {}
        forged = [n for n, r in harness.items() if n in reports
                  and (r.get("outcome") or "failed") != _combine(reports[n])[0]]
        if forged:
            # The harness's file disagrees with what pytest reported test by test: the code
            # under test rewrote it (an atexit handler, say). Nothing of this run counts.
            for nodeid in pending:
                done[nodeid] = {"outcome": "failed", "message":
                                f"Problem {problem}: the results of this run were changed by the code "
                                "under test (they disagree with pytest's own reports); its tests score zero."}
            status, reason, pending = "results tampered with", "", []
            outputs.append(f"tampered results for: {forged[:5]}")
            break
        for nodeid in list(pending):
            if nodeid in harness:
                r = harness[nodeid]
                done[nodeid] = {"outcome": r.get("outcome") or r.get("status") or "failed",
                                "message": r.get("message") or r.get("output") or "",
                                "sentence": r.get("sentence"), "grader_error": r.get("grader_error") is True}
            elif nodeid in reports and any(r["when"] == "teardown" for r in reports[nodeid]):
                outcome, message = _combine(reports[nodeid])
                done[nodeid] = {"outcome": outcome, "message": message}
        culprit = current if current in pending and current not in done else None
        if culprit:
            why = stop[1] if stop else policy.describe_exit(proc.returncode, "the grading process")
            done[culprit] = {"outcome": "failed", "message": f"Problem {problem}: {why}."}
        progress = [n for n in pending if n in done]
        pending = [n for n in pending if n not in done]
        if stop and stop[0] == "problem":
            status = "time limit"
            reason = stop[1] + ": this test did not run."
            break
        if pending and (not progress or attempts >= MAX_ATTEMPTS):
            status = "crashed"
            reason = (f"Problem {problem}'s grading process stopped (exit status {proc.returncode}) "
                      "before this test ran.")
            break
        if pending and clock.over_problem():
            status, reason = "time limit", f"Problem {problem}'s time limit ({limit:.0f} s) was reached before this test ran."
            break
        if culprit and status == "graded":
            status = "graded after a restart"
    else:
        reason = ""
    for nodeid in pending:
        done[nodeid] = {"outcome": "failed", "message": reason}
    shutil.rmtree(sandbox_base, ignore_errors=True)
    shutil.rmtree(scratch, ignore_errors=True)
    return {"status": status, "seconds": round(time.monotonic() - started, 1), "attempts": attempts,
            "memory_mib": memory, "output_tail": "\n".join(outputs)[-20000:], "results": done,
            "notes": notes}


# --------------------------------------------------------------------------- results
def _scrub(text: str, work: Path | None) -> str:
    """Grader paths never reach the results: the repository and the work folder are renamed."""
    text = text.replace(str(REPO_ROOT), "<kit>")
    if work is not None:
        text = text.replace(str(work / "kit"), "<submission>").replace(str(work), "<grading>")
    return text


# --------------------------------------------------------------------------- the command
GUARD_ONLY = ("the student's code runs behind the worker guard only, which native code (TensorFlow's "
              "own file operations, say) can get past: for full isolation grade as root with the "
              f"user {STUDENT_USER} (Gradescope does; create it with useradd --system --no-create-home "
              f"{STUDENT_USER})")


def _student_user(name: str | None):
    """(the user the workers will run as, a warning); raises SetupError for --run-as naming a
    user that does not exist (the workers would not run as the user asked for)."""
    if os.geteuid() != 0:
        return None, f"not running as root: {GUARD_ONLY}"
    import pwd
    if name:
        try:
            return pwd.getpwnam(name), None
        except KeyError:
            raise SetupError(f"--run-as {name}: there is no user '{name}' on this machine (create it "
                             f"with useradd --system --no-create-home {name}, or leave out --run-as "
                             f"to run the workers as {STUDENT_USER})") from None
    try:
        return pwd.getpwnam(STUDENT_USER), None
    except KeyError:
        return None, (f"running as root and the user '{STUDENT_USER}' does not exist: the "
                      f"workers run as root; {GUARD_ONLY}")


def _check_user(user) -> str | None:
    """None when the unprivileged user owns nothing of the kit and can run this Python (the
    workers' interpreter)."""
    owned = policy.owned_kit_path(user)
    if owned:
        return f"grader setup: {owned}"
    # The import below takes seconds: a success is remembered for this user and this exact
    # Python and packages (a later failure still shows, when the workers cannot start).
    key = json.dumps(_python_key(user))
    if policy.recall(f"python-ok-{user.pw_uid}") == key:
        return None
    try:
        proc = subprocess.run([sys.executable, "-I", "-c", "import numpy, tensorflow"], cwd="/",
                              env={"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "HOME": "/",
                                   "TF_CPP_MIN_LOG_LEVEL": "3"},
                              capture_output=True, text=True, timeout=180,
                              preexec_fn=policy.limits(180, user, DEFAULTS["memory_gb"], 1, DEFAULTS["processes"]))
    except (OSError, subprocess.SubprocessError) as exc:
        proc = argparse.Namespace(returncode=-1, stderr=str(exc))
    if proc.returncode != 0:
        return (f"grader setup: the user '{user.pw_name}' cannot run {sys.executable} with numpy and "
                f"TensorFlow ({proc.stderr.strip()[-300:]}); make the interpreter and its packages "
                "readable by other users (chmod o+rX on them and o+x on the folders above)")
    policy.remember(f"python-ok-{user.pw_uid}", key)
    return None


def _python_key(user) -> list:
    """What _check_user's success depends on: the user, the interpreter and where numpy and
    TensorFlow lie, with their modification times (found without importing them)."""
    import importlib.util
    paths = [os.path.realpath(sys.executable)]
    for name in ("numpy", "tensorflow"):
        spec = importlib.util.find_spec(name)
        if spec and spec.origin:
            paths += [spec.origin, os.path.dirname(spec.origin)]
    stamps = []
    for p in paths:
        try:
            info = os.stat(p)
            stamps.append([p, info.st_mtime_ns, info.st_mode])
        except OSError:
            stamps.append([p, None, None])
    return [user.pw_uid, user.pw_gid, os.getgrouplist(user.pw_name, user.pw_gid), stamps]


def grade(submission, problems=(1, 2, 3), opts=None, manifest=None, work_root=None) -> dict:
    """Grade one submission; returns the results document (never raises for a bad submission)."""
    opts = opts or argparse.Namespace(**DEFAULTS, run_as=None, keep=False, only=None, shared_user=False)
    t0 = time.monotonic()
    deadline = t0 + opts.total
    results = results_doc.empty(str(submission))
    try:
        check_setup(problems)
        manifest = manifest or build_manifest(getattr(opts, "only", None))
    except SetupError as exc:
        results["setup_error"] = str(exc)
        results["execution_time"] = round(time.monotonic() - t0, 1)
        return results
    results["manifest_digest"] = manifest["digest"]
    tests = [t for t in manifest["tests"] if _problem_of(t) in problems]
    try:
        user, warning = _student_user(getattr(opts, "run_as", None))
    except SetupError as exc:
        results["setup_error"] = str(exc)
        results["execution_time"] = round(time.monotonic() - t0, 1)
        return results
    if warning:
        results["warnings"].append(warning)
        print(f"grade.py: warning: {warning}", file=sys.stderr)
    if user is not None:
        # One grading per student user at a time, from here on (the check below runs as the user:
        # another grading's clean-up, which kills every process of the user, must not hit it).
        policy.user_lock(user)
        problem = _check_user(user)
        if problem:
            policy.user_unlock(user)
            results["setup_error"] = problem
            results["execution_time"] = round(time.monotonic() - t0, 1)
            return results
    if user is not None:
        # One grading per student user at a time (its processes and files are removed between
        # workers); the repository hardened while grading (undone at the end); the folders the
        # user may write in, found once for this grading.
        policy.harden_repository()
        opts.sweep = policy.writable_places(user, policy.sweep_skip())
        policy.kill_user(user.pw_uid)
        policy.remove_user_files(user.pw_uid, opts.sweep)
    work = Path(tempfile.mkdtemp(prefix="grade-", dir=work_root))
    try:
        os.chmod(work, 0o700)  # the submission's copy and the results: for the trusted side only
        runs = {}
        try:
            kit, notes = discover(Path(submission), work, problems)
            results["notes"] = notes
        except SubmissionError as exc:
            results["notes"] = [f"the submission could not be read: {exc}; every part gets zero"]
            kit = None
        for problem in problems:
            mine = [t for t in tests if _problem_of(t) == problem]
            if kit is None:
                runs[problem] = {"status": "not graded", "results": {
                    t["nodeid"]: {"outcome": "failed", "message": results["notes"][0]} for t in mine}}
            elif time.monotonic() >= deadline:
                runs[problem] = {"status": "time limit", "results": {
                    t["nodeid"]: {"outcome": "failed", "message":
                                  f"the whole grading's time limit ({opts.total:.0f} s) was reached "
                                  f"before Problem {problem} ran"} for t in mine}}
            else:
                runs[problem] = run_problem(problem, kit, work, mine, opts, deadline, user)
            results["problems"][str(problem)] = {
                k: (_scrub(v, work) if isinstance(v, str) else v)
                for k, v in runs[problem].items() if k not in ("results", "notes")}
            results["notes"] += [_scrub(n, work) for n in runs[problem].get("notes", ())]
        results.update(merge(tests, runs, lambda text: _scrub(text, work)))
        results["complete"] = True
    finally:
        if user is not None:  # nothing of the student user outlives the grading
            policy.kill_user(user.pw_uid)
            policy.remove_user_files(user.pw_uid, getattr(opts, "sweep", None))
        if not getattr(opts, "keep", False):
            shutil.rmtree(work, ignore_errors=True)
        else:
            results["work_dir"] = str(work)
        policy.restore_repository()
        policy.user_unlock(user)
    results["execution_time"] = round(time.monotonic() - t0, 1)
    return results


def print_table(results: dict, out=sys.stdout) -> None:
    if results.get("setup_error"):
        print(f"SETUP ERROR: {results['setup_error']}", file=out)
        return
    for note in results["notes"]:
        print(f"note: {note}", file=out)
    for n, p in results["problems"].items():
        print(f"Problem {n}: {p.get('status')} in {p.get('seconds', 0)} s"
              + (f" ({p['attempts']} runs)" if p.get("attempts", 1) > 1 else ""), file=out)
    print(f"{'part':<8}{'tests passed':>14}{'points':>12}", file=out)
    for label, row in results["parts"].items():
        print(f"{label:<8}{str(row['passed']) + '/' + str(row['tests']):>14}"
              f"{row['score']:>7g}/{row['max_score']:<4g}", file=out)
    for label, row in results["e2e"].items():
        print(f"{label + '*':<8}{str(row['passed']) + '/' + str(row['tests']):>14}"
              f"{row['score']:>7g}/{row['max_score']:<4g}", file=out)
    print(f"{'total':<22}{results['score']:>7g}/{results['max_score']:<4g}"
          + ("   (* end-to-end check)" if results["e2e"] else ""), file=out)


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("submission", nargs="?", help="the submission: a folder or a .zip")
    parser.add_argument("--check-setup", action="store_true",
                        help="only check that this machine can grade (data sets, test list), then exit")
    parser.add_argument("--out", default="results.json", help="results file (default: results.json)")
    parser.add_argument("--gradescope-json", default=None, help="also write Gradescope's results.json here")
    parser.add_argument("--problems", default="1,2,3", help="problems to grade, e.g. 1,3 (default 1,2,3)")
    parser.add_argument("--time-limit-per-test", dest="per_test", type=float, default=DEFAULTS["per_test"])
    parser.add_argument("--time-limit-per-part", dest="per_part", type=float, default=None,
                        help="worker seconds for all of a part's tests (default: tests/points.toml "
                             "[time_limits])")
    parser.add_argument("--time-limit-per-problem", dest="per_problem", type=float, default=DEFAULTS["per_problem"])
    parser.add_argument("--total-time-limit", dest="total", type=float, default=DEFAULTS["total"])
    parser.add_argument("--memory-limit-gb", dest="memory_gb", type=float, default=DEFAULTS["memory_gb"],
                        help="address-space limit of a grading process (TensorFlow needs about 3)")
    parser.add_argument("--file-size-limit-mb", dest="file_size_mb", type=float, default=DEFAULTS["file_size_mb"])
    parser.add_argument("--process-limit", dest="processes", type=int, default=DEFAULTS["processes"],
                        help="processes and threads of the unprivileged user (root only)")
    parser.add_argument("--output-limit-kb", dest="output_kb", type=int, default=DEFAULTS["output_kb"])
    parser.add_argument("--run-as", default=None, help=f"user the student's code runs as when root (default {STUDENT_USER})")
    parser.add_argument("--shared-user", action="store_true",
                        help=argparse.SUPPRESS)  # no longer needed: leftovers are found by a per-run tag
    parser.add_argument("--manifest", default=None, help="test list from an earlier collection (grade_all.py)")
    parser.add_argument("--only", default=None, help=argparse.SUPPRESS)  # -k subset: the kit's own tests
    parser.add_argument("--keep", action="store_true", help="keep the work folder (debugging)")
    parser.add_argument("--quiet", action="store_true", help="print nothing but errors")
    args = parser.parse_args(argv)
    if args.submission is None and not args.check_setup:
        parser.error("name the submission to grade (a folder or a .zip), or pass --check-setup")
    try:
        args.problem_list = sorted({int(p) for p in args.problems.split(",") if p.strip()})
    except ValueError:
        parser.error(f"--problems must list problem numbers like 1,2,3, not {args.problems!r}")
    if not args.problem_list or any(p not in GRADED for p in args.problem_list):
        parser.error(f"--problems must name some of 1, 2, 3, not {args.problems!r}")
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.check_setup:
        try:
            user, _ = _student_user(args.run_as)
            problem = user and _check_user(user)
            if problem:
                raise SetupError(problem)
            check_setup(GRADED)
            manifest = build_manifest(args.only)
        except SetupError as exc:
            print(f"grade.py: {exc}", file=sys.stderr)
            return 3
        if user is not None:
            _warn_of_other_copies(user)
        counts = {p: sum(_problem_of(t) == p for t in manifest["tests"]) for p in GRADED}
        print("ready to grade: " + ", ".join(f"Problem {p}: {n} graded tests" for p, n in counts.items())
              + f"; {sum(t['points'] for t in manifest['tests']):g} points")
        return 0
    manifest = json.loads(Path(args.manifest).read_text()) if args.manifest else None
    # SIGTERM (a platform's own time limit) unwinds like Ctrl+C: children are killed, and the
    # results file still says what happened.
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(143))
    try:
        results = grade(args.submission, args.problem_list, args, manifest)
    except (KeyboardInterrupt, SystemExit, Exception) as exc:
        interrupted = not isinstance(exc, Exception)
        write_json(args.out, {"schema": SCHEMA, "submission": str(args.submission), "complete": False,
                              "setup_error": None if interrupted else f"grade.py failed: {exc!r}",
                              "notes": ["grading was interrupted"] if interrupted else [],
                              "tests": [], "parts": {}, "e2e": {}, "score": 0.0, "max_score": 0.0})
        if interrupted:
            raise
        print(f"grade.py: internal error: {exc!r}", file=sys.stderr)
        results = json.loads(Path(args.out).read_text())
        if args.gradescope_json:
            write_json(args.gradescope_json, to_gradescope(results))
        return 3
    write_json(args.out, results)
    if args.gradescope_json:
        write_json(args.gradescope_json, to_gradescope(results))
    if not args.quiet:
        print_table(results)
        print(f"results written to {args.out}")
    elif results.get("setup_error"):
        print(f"grade.py: {results['setup_error']}", file=sys.stderr)
    return 3 if results.get("setup_error") else 0


if __name__ == "__main__":
    sys.exit(main())
