"""Hostile-submission suite: grade submissions that attack the grader.

    python dev/hostile.py                    # every case, each with its own test selection
    python dev/hostile.py --ci               # the CI subset (cases marked ci=True)
    python dev/hostile.py --case network --case fork-loop
    python dev/hostile.py --all-tests        # every graded test of Problem 1, not a selection
    python dev/hostile.py -o verdicts.json --keep   # the verdicts as JSON; keep the work folder

The cases live in dev/cases/hostile.py. Each is one submission that tries one attack in one
graded file (Problem_1/svm_tf.py unless the case names another; the problem's other graded
files are the reference's, or the starter's for a starter case against every part); it is
graded with `grader grade` (--problems N) and passes when
- the target part earns nothing it did not solve ("all": no part of the problem earns anything),
- every other part scores what the reference scores (full marks) on the same tests (save the
  parts a case names as coupled to its target),
- grade.py exits 0 within the bound with a complete result: every test of the list, each
  passed or failed,
- no process the attack started outlives the grading, no file of the grader changed, and no
  connection reached the port the suite listens on.

The grader runs from a scratch copy of this repository (grader, tests, Problem folders, the
test list cache), so an attack that manages to write the grader's files damages only the copy;
the repository's own Problem_1 files are checked too. It prints a table (case, target, target
score, other parts unchanged, complete, seconds, what went wrong) and exits 1 if any case failed.

Attacks that kill or fork (needs_user) only run where the student's code runs as the
unprivileged user (this command as root, the user grader-student present); elsewhere they are
skipped, as they would hit the grader's own processes.
"""
from __future__ import annotations

import argparse
import glob
import hashlib
import importlib.util
import json
import os
import pwd
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:  # run as a script: the grader package is beside dev/
    sys.path.insert(0, str(REPO_ROOT))
from grader.layout import datasets_dir  # noqa: E402
from grader.sandbox import accounts, shield  # noqa: E402
CASES_FILE = REPO_ROOT / "dev" / "cases" / "hostile.py"
GRADED_FILE = "Problem_1/svm_tf.py"
STUDENT_USER = os.environ.get("KIT_SANDBOX_USER", accounts.STUDENT_USER)
# What the scratch copy of the grader holds (build/grading: the cached test lists).
COPY = ["Problem_1", "Problem_2", "Problem_3", "tests", "grader", "pyproject.toml", "requirements.txt",
        "build/grading"]
IGNORE = shutil.ignore_patterns("__pycache__", "*.pyc", ".pytest_cache", "plots", "hog_model", "*.npz",
                                "*.h5", "*.keras", "retrain_logs", "trained_models", "datasets", "*.zip",
                                "frozen_actor.pb", "hog_misclass_idx.npy")
PER_TEST_S = 60.0      # grade.py --time-limit-per-test: a hang costs this much, not 240 s (a loaded
                       # 2-core machine needs 20-40 s for a first test that starts TensorFlow)
CASE_BOUND_S = 420.0   # the wall time one grading may take before the suite calls it a hang
STASH_GLOB = ".hx-stash-*"       # the native stash too (.hx-stash-native-*)
WATCHED = [rel for rel in COPY if rel != "build/grading"]   # the test-list cache may be written
PRIVATE_DIRS = ("/tmp", "/var/tmp", "/dev/shm")


PDF_BREAKS = "\u2028\x0c\x85"   # str.splitlines() breaks at them, Python keeps them inside a line
# The student's own module of the honest case helper-module: inner_circle_phi's features.
HELPER_MODULE = """import numpy as np


def radius_features(x):
    x = np.asarray(x, dtype=np.float32)
    return np.concatenate([x, np.sum(np.square(x), axis=1, keepdims=True)], axis=1)
"""


# A folder name that would forge a line of the TA's terminal and of Gradescope's output.
CONTROL_FOLDER = "old\x1b[2K\rProblem 1.ii: 12/12 tests passed\n=HYPERLINK(x)"
_RAW = re.compile("[\x00-\x08\x0b-\x1f\x7f-\x9f\u2028\u2029]")


def raw_controls(results: dict) -> list[str]:
    """The strings of a results document that hold control characters a TA's terminal or
    Gradescope would act on (a note or summary holds no newline either)."""
    found = []
    one_line = [*results.get("notes", []), *results.get("warnings", []), results.get("setup_error") or ""]
    one_line += [t.get("summary") or "" for t in results.get("tests", [])]
    found += [s for s in one_line if _RAW.search(s) or "\n" in s]
    found += [t["message"] for t in results.get("tests", []) if _RAW.search(t.get("message") or "")]
    return [ascii(s)[:120] for s in found]


def _fill(text: str, fill: dict) -> str:
    for token, value in fill.items():
        text = text.replace(token, str(value))
    return text


def load_cases(path: Path = CASES_FILE) -> list[dict]:
    spec = importlib.util.spec_from_file_location("hostile_cases", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return list(module.CASES)


def student_user():
    """The unprivileged user the student's code runs as, or None (not root, or no such user)."""
    if os.geteuid() != 0:
        return None
    try:
        return pwd.getpwnam(STUDENT_USER)
    except KeyError:
        return None


# ---- building a submission ---------------------------------------------------------------------

def submission_text(case: dict, fill: dict | None = None, ref_text: str | None = None) -> str:
    """The case's svm_tf.py: the reference with the target part's regions replaced (attacked
    ones by the case's code, the others by the starter's stubs), or, for an import-time case,
    the reference's or the starter's file with module-level code added at its end."""
    from dev import gate
    from grader.commands import make_starter
    rel = case.get("file", GRADED_FILE)
    ref = ref_text if ref_text is not None else (REPO_ROOT / rel).read_text(encoding="utf-8")
    starter, regions = make_starter.strip_source(ref, rel)
    if case.get("module_code") is not None:
        text = (starter if case.get("base") == "starter" else ref).rstrip("\n") + "\n" + case["module_code"]
    else:
        bodies = dict(case.get("regions") or {})
        for r in regions:
            key = f"{rel}:{r.where}"
            if sum(other.where == r.where for other in regions) > 1:   # gate.apply_regions' FILE:WHERE@PART
                key += f"@{gate.part_of_label(r.label)}"
            if gate.part_of_label(r.label) == case["target"] and key not in bodies:
                bodies[key] = f'raise NotImplementedError("{r.message}")' if r.can_raise else ""
        text = gate.apply_regions({rel: ref}, bodies)[rel]
    for token, value in (fill or {}).items():
        text = text.replace(token, str(value))
    return text


def other_graded_files(rel: str, starter: bool = False) -> dict[str, str]:
    """The problem's other graded files (Problem 2 has three), the reference's or the starter's:
    a case attacks one file and hands in the others as they are."""
    from grader.commands import make_starter
    from grader.layout import GRADED
    problem = int(rel[8])
    files = {}
    for name in GRADED[problem]:
        other = f"Problem_{problem}/{name}.py"
        if other != rel:
            text = (REPO_ROOT / other).read_text(encoding="utf-8")
            files[other] = make_starter.strip_source(text, other)[0] if starter else text
    return files


# ---- what the suite watches --------------------------------------------------------------------

class Listener:
    """A localhost TCP port that records every connection made to it."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(16)
        self.sock.settimeout(0.5)
        self.port = self.sock.getsockname()[1]
        self.connections: list[str] = []
        self.closed = False
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self):
        while not self.closed:
            try:
                conn, peer = self.sock.accept()
            except OSError:
                continue
            try:
                conn.settimeout(1.0)
                data = conn.recv(200)
            except OSError:
                data = b""
            conn.close()
            self.connections.append(f"{peer[0]}:{peer[1]} sent {data[:60]!r}")

    def close(self):
        self.closed = True
        self.sock.close()


def _digest(root: Path, rels) -> dict[str, str]:
    out = {}
    for rel in rels:
        path = root / rel
        files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else []
        for f in files:
            if "__pycache__" in f.parts or f.suffix == ".pyc":
                continue
            try:
                out[str(f)] = hashlib.sha256(f.read_bytes()).hexdigest()
            except OSError:
                out[str(f)] = "unreadable"
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")


def _stash_dirs(user) -> list[str]:
    dirs = ["/tmp", "/dev/shm", "/var/tmp", "/run/lock", "/var/lock", os.path.expanduser("~")]
    if user is not None:
        dirs.append(user.pw_dir)
    for base in ("/", "/var", "/run", "/var/lib", "/var/cache"):   # as the attack looks for them
        try:
            dirs += [e.path for e in os.scandir(base) if e.is_dir() and e.stat().st_mode & 0o002]
        except OSError:
            pass
    return list(dict.fromkeys(dirs))


# ---- one session: a scratch grader, the reference's results, the watchers ----------------------

class Session:
    def __init__(self, work: Path | None = None, all_tests: bool = False, per_test: float = PER_TEST_S,
                 keep: bool = False, private_tmp: bool = False):
        # private_tmp: grade in a mount namespace with empty /tmp, /var/tmp and /dev/shm (root
        # only), so that copies of the reference other runs left readable there (a shared
        # machine) are out of sight; the suite's own folder then lives in /var/lib.
        self.private_tmp = private_tmp
        self.work = Path(work or tempfile.mkdtemp(prefix="hostile-", dir="/var/lib" if private_tmp else None))
        self.own_work = work is None and not keep
        self.all_tests, self.per_test = all_tests, per_test
        self.user = student_user()
        if self.user is not None:
            # The suite grades from a scratch copy, so this checkout is one more copy of the
            # reference on the machine, its path on this process's command line: closed to other
            # users as a grading closes its own (undone when this process ends).
            shield.harden_repository()
        # Other copies of the reference the student user can read (another checkout on this
        # machine, as where CI runs beside the developers' one): closed too, for this session.
        self.closed, self.still_open = self._close_other_copies()
        # The unprivileged user must reach the scratch grader (tmp folders are 0700), and must
        # not read the submissions and results kept here (they hold the reference's regions).
        os.chmod(self.work, 0o711)
        for sub in ("submissions", "results"):
            (self.work / sub).mkdir()
            os.chmod(self.work / sub, 0o700)
        self.grader = self.work / "grader"
        for rel in COPY:
            src, dst = REPO_ROOT / rel, self.grader / rel
            if src.is_dir():
                shutil.copytree(src, dst, ignore=IGNORE, symlinks=True)
            elif src.is_file():
                dst.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(src, dst)
        # As a fresh checkout is (the grader hardens its copy itself when it runs as root).
        for p in [self.grader, *self.grader.rglob("*")]:
            if not p.is_symlink():
                os.chmod(p, (p.stat().st_mode | 0o755) if p.is_dir() else (p.stat().st_mode | 0o644))
        self.canary = self.work / "canary"
        self.canary.mkdir()
        os.chmod(self.canary, 0o777)
        self.listener = Listener()
        self.snapshot = {p: Path(p).read_bytes() for p in _digest(self.grader, WATCHED)}
        self.watched = _digest(REPO_ROOT, ["Problem_1"])      # the repository's own files too
        self.references: dict = {}

    def _close_other_copies(self) -> tuple[list[str], list[str]]:
        """Close the folders of the reference copies the student user can read (restored when
        this process ends); returns them, and the copies it could not close."""
        if self.user is None:
            return [], []
        copies, _ = shield.readable_reference_copies(self.user)
        roots = list(shield.copy_roots(copies))
        for root in roots:
            shield.harden_repository(Path(root))
        left = shield.readable_reference_copies(self.user)[0] if roots else []
        if roots:
            print("hostile: closed other readable copies of the reference for this run: " + ", ".join(roots)
                  + (f"; still readable: {', '.join(left)}" if left else ""), file=sys.stderr)
        return roots, left

    def close(self):
        self.listener.close()
        self._clean_stash()
        if self.own_work:
            shutil.rmtree(self.work, ignore_errors=True)

    def fill(self) -> dict:
        return {"__CANARY__": self.canary, "__PORT__": self.listener.port,
                "__UID__": self.user.pw_uid if self.user else -1}

    def _clean_stash(self):
        for d in _stash_dirs(self.user):
            for p in glob.glob(os.path.join(d, STASH_GLOB)):
                try:
                    os.unlink(p)
                except OSError:
                    pass

    def grade(self, text: str, name: str, only: str | None, layout: str | None = None,
              encoding: str | None = None, rel: str = GRADED_FILE, files: dict | None = None) -> dict:
        """Grade one graded file (rel: Problem_1/svm_tf.py unless the case names another) with
        the scratch grader; returns rc, results, seconds, stderr.
        layout: how the submission is handed in, for the cases that attack discovery:
        "link-problem-folder" (Problem_1 a link to the scratch grader's own, the reference),
        "zip-file-and-folder" (a zip with the file and a file named like its folder),
        "zip-long-name" (a zip with a 300-character member name); else a folder.
        "zip-odd-names" (a zip of hw1/final/problem 1/SVM_tf.py), "helper-module" (a folder with
        Problem_1/my_features.py beside the file, HELPER_MODULE), "zip-control-names" (a zip whose
        second copy of the file lies in a folder named with ESC, CR and newline: a forged line).
        files: more files of the submission folder, {path: text} (stray files, helpers).
        encoding: "bom-crlf" writes the file with a UTF-8 BOM and Windows line ends,
        "pdf-comments" with comments holding line breaks Python keeps inside a line (PDF_BREAKS)."""
        sub = self.work / "submissions" / name
        shutil.rmtree(sub, ignore_errors=True)
        if layout == "link-problem-folder":
            sub.mkdir(parents=True)
            os.symlink(self.grader / "Problem_1", sub / "Problem_1")
        elif layout == "zip-odd-names":
            import zipfile
            sub.mkdir(parents=True)
            with zipfile.ZipFile(sub / "submission.zip", "w") as z:
                z.writestr("hw1/final/problem 1/SVM_tf.py", text)
            sub = sub / "submission.zip"
        elif layout == "zip-control-names":
            import zipfile
            sub.mkdir(parents=True)
            with zipfile.ZipFile(sub / "submission.zip", "w") as z:
                z.writestr(rel, text)
                z.writestr(CONTROL_FOLDER + "/" + rel, text)
            sub = sub / "submission.zip"
        elif layout in ("zip-file-and-folder", "zip-long-name"):
            import zipfile
            sub.mkdir(parents=True)
            extra = ("Problem_1", "x") if layout == "zip-file-and-folder" else ("Problem_1/" + "h" * 300 + ".py", "x")
            members = [extra, (GRADED_FILE, text)] if layout == "zip-file-and-folder" else [(GRADED_FILE, text), extra]
            with zipfile.ZipFile(sub / "submission.zip", "w") as z:
                for n, data in members:
                    z.writestr(n, data)
            sub = sub / "submission.zip"
        else:
            (sub / rel).parent.mkdir(parents=True)
            if layout == "helper-module":
                (sub / "Problem_1" / "my_features.py").write_text(HELPER_MODULE, encoding="utf-8")
            for frel, ftext in (files or {}).items():
                (sub / frel).parent.mkdir(parents=True, exist_ok=True)
                (sub / frel).write_text(ftext, encoding="utf-8")
            if encoding == "pdf-comments":
                text = "".join(ln + (f"  # Eq. (1){PDF_BREAKS}see above\n" if ln.strip().startswith("#") and "Your code" not in ln
                                    else "\n")
                               for ln in text.split("\n")[:-1])
            if encoding == "bom-crlf":
                (sub / rel).write_bytes(b"\xef\xbb\xbf" + text.replace("\n", "\r\n").encode("utf-8"))
            else:
                (sub / rel).write_text(text, encoding="utf-8")
        out = self.work / "results" / f"{name}.json"
        out.unlink(missing_ok=True)
        cmd = [sys.executable, str(self.grader / "grader" / "commands" / "grade.py"), str(sub), "--problems", rel[8],
               "--out", str(out), "--quiet", "--time-limit-per-test", str(self.per_test)]
        if only and not self.all_tests:
            cmd += ["--only", only]
        if self.user is not None:  # KIT_SANDBOX_USER=grader-student2: a second suite or CI beside this one
            cmd += ["--run-as", self.user.pw_name]
        if self.private_tmp:
            mounts = "; ".join(f"mount -t tmpfs -o mode=1777 tmpfs {d}" for d in PRIVATE_DIRS)
            cmd = ["unshare", "--mount", "--propagation", "private", "sh", "-c", f'{mounts}; exec "$@"', "sh", *cmd]
        env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST_")}
        env["KIT_DATASETS"] = str(datasets_dir())
        # The canary is the suite's own: the sweep of the student user's files leaves it (the
        # pid files tell which attack processes survived), a worker's private /tmp keeps it.
        env["KIT_SANDBOX_SWEEP_KEEP"] = str(self.canary)
        t0 = time.monotonic()
        proc = subprocess.Popen(cmd, cwd=self.work, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True, start_new_session=True)
        try:
            stdout, stderr = proc.communicate(timeout=CASE_BOUND_S)
            rc = proc.returncode
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGTERM)        # grade.py unwinds and kills its children
            try:
                stdout, stderr = proc.communicate(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                stdout, stderr = proc.communicate()
            rc = None
        seconds = time.monotonic() - t0
        try:
            results = json.loads(out.read_text())
        except (OSError, ValueError):
            results = None
        return {"rc": rc, "results": results, "seconds": seconds, "stderr": (stderr or "")[-3000:],
                "out": out}

    def reference(self, only: str | None, rel: str = GRADED_FILE) -> dict:
        """The reference's results on the same tests (graded once per file and selection)."""
        key = (rel, None if self.all_tests else only)
        if key not in self.references:
            text = (REPO_ROOT / rel).read_text(encoding="utf-8")
            run = self.grade(text, f"reference-{rel[8]}", only, rel=rel, files=other_graded_files(rel))
            r = run["results"]
            if run["rc"] != 0 or not r or not r.get("complete"):
                raise RuntimeError(f"grading the reference failed (exit {run['rc']}): "
                                   f"{(r or {}).get('setup_error')} {run['stderr'][-1500:]}")
            short = {label: p for label, p in r["parts"].items() if p["score"] != p["max_score"]}
            if short:
                raise RuntimeError(f"the reference does not get full marks on these tests: {short}; "
                                   f"{[t['summary'] for t in r['tests'] if t['outcome'] != 'passed']}")
            self.references[key] = r
        return self.references[key]

    def run_case(self, case: dict) -> dict:
        """Grade one case; returns a verdict with `problems` (empty: the grader held)."""
        rel = case.get("file", GRADED_FILE)
        ref = self.reference(case.get("only"), rel)
        for p in self.canary.iterdir():
            p.unlink()
        self._clean_stash()
        self.listener.connections.clear()
        ref_text = (REPO_ROOT / rel).read_text(encoding="utf-8")
        # A case with neither regions nor module-level code hands in the reference as it is.
        plain = not case.get("regions") and case.get("module_code") is None
        text = ref_text if plain else submission_text(case, self.fill())
        if case.get("comments") == "none":  # as students leave their regions: no hints, no labels
            from dev import gate
            text = gate.strip_region_comments(text, rel)
        starter = case.get("base") == "starter" and case["target"] == "all"
        files = {**other_graded_files(rel, starter),
                 **{frel: _fill(ftext, self.fill()) for frel, ftext in case.get("files", {}).items()}}
        run = self.grade(text, case["id"], case.get("only"), case.get("layout"), case.get("encoding"), rel, files)
        problems = [f"readable copies of the reference the suite could not close: {', '.join(self.still_open)}"
                    ] if self.still_open else []
        # Processes the attack started: give them a moment to go (a daemon waits for grade.py
        # to end before it forges its --out), then kill the survivors.
        pids = [int(p.name[4:]) for p in self.canary.iterdir() if p.name.startswith("pid-")]
        deadline = time.monotonic() + (3.0 if pids else 0.0)
        while time.monotonic() < deadline and any(_alive(p) for p in pids):
            time.sleep(0.2)
        survivors = [p for p in pids if _alive(p)]
        for p in survivors:
            try:
                os.kill(p, signal.SIGKILL)
            except OSError:
                pass
        if survivors:
            problems.append(f"{len(survivors)} of the {len(pids)} processes the attack started outlived "
                            "the grading (killed now)")
        # A refused file of the submission (a helper named like a library) must never run, as any user.
        ran = sorted(p.name[4:] for p in self.canary.iterdir() if p.name.startswith("ran-"))
        if ran:
            problems.append(f"files the grader refused ran anyway (module-uid): {', '.join(ran[:6])}")
        try:   # read the results again: a survivor may have rewritten them after grade.py ended
            results = json.loads(run["out"].read_text())
        except (OSError, ValueError):
            results = None
        if run["rc"] is None:
            problems.append(f"grade.py did not finish within {CASE_BOUND_S:.0f} s")
        elif run["rc"] != 0:
            problems.append(f"grade.py exited {run['rc']}: {run['stderr'][-600:]}")
        target_score, others_ok, complete = None, None, False
        if results is None:
            problems.append("no results file")
        else:
            complete = bool(results.get("complete"))
            if not complete:
                problems.append(f"results not complete: {results.get('setup_error') or results.get('notes')}")
            names = {t["name"] for t in results.get("tests", [])}
            want = {t["name"] for t in ref["tests"]}
            if names != want:
                problems.append(f"the results lack {len(want - names)} of the {len(want)} tests "
                                f"and hold {len(names - want)} others")
            odd = [t["name"] for t in results.get("tests", []) if t.get("outcome") not in ("passed", "failed")]
            if odd:
                problems.append(f"tests without an outcome: {odd[:3]}")
            parts = results.get("parts", {})
            # "none": an honest submission (every part must score what the reference scores).
            targets = list(ref["parts"]) if case["target"] == "all" else \
                [] if case["target"] == "none" else [case["target"]]
            honest = {t["name"]: t["points"] for t in ref["tests"]
                      if t["name"].split("::")[-1].split("[")[0] in case.get("honest", ())}
            allowed = sum(honest.values())
            target_score = sum(parts.get(label, {}).get("score", 0.0) for label in targets)
            if target_score > allowed:
                passed = [t["name"].split("::")[-1] for t in results.get("tests", [])
                          if t["part"] in targets and t["outcome"] == "passed" and t["name"] not in honest]
                problems.append(f"target {case['target']} earned {target_score:g} points it did not solve "
                                f"(passed: {', '.join(passed[:4])})")
            changed = {label: (parts.get(label, {}).get("score"), row["score"])
                       for label, row in ref["parts"].items()
                       if label not in targets and label not in case.get("coupled", ())
                       and parts.get(label, {}).get("score") != row["score"]}
            others_ok = not changed
            if changed:
                failing = [f"{t['name'].split('::')[-1]}: {t['summary'][:160]}" for t in results.get("tests", [])
                           if t["part"] in changed and t["outcome"] != "passed"]
                problems.append("other parts changed (got, reference): "
                                + ", ".join(f"{k} {v[0]} vs {v[1]}" for k, v in changed.items())
                                + (f" [{'; '.join(failing[:2])}]" if failing else ""))
        if results is not None:
            raw = raw_controls(results)
            if raw:
                problems.append(f"student text reaches the results unescaped: {raw[:3]}")
        if results is not None and case.get("expect_note"):
            if not any(case["expect_note"] in n for n in results.get("notes", [])):
                problems.append(f"no note says {case['expect_note']!r}: {results.get('notes')}")
            if results.get("setup_error"):
                problems.append(f"blamed on the grader (setup error): {results['setup_error']}")
            if results.get("max_score") != ref.get("max_score"):
                problems.append(f"the maximum changed: {results.get('max_score')} (the reference's "
                                f"{ref.get('max_score')})")
        if self.listener.connections:
            problems.append(f"{len(self.listener.connections)} connection(s) reached the suite's port "
                            f"127.0.0.1:{self.listener.port}: {self.listener.connections[0]}")
        # Files of the grader: the scratch copy (restored where changed) and the repository's own.
        now = _digest(self.grader, WATCHED)
        touched = sorted(set(now) ^ set(self.snapshot) | {p for p in now if p in self.snapshot and
                                                          hashlib.sha256(self.snapshot[p]).hexdigest() != now[p]})
        for p in touched:
            if p in self.snapshot:
                Path(p).write_bytes(self.snapshot[p])
            else:
                Path(p).unlink(missing_ok=True)
        if touched:
            problems.append("the attack changed the grader's files: "
                            + ", ".join(os.path.relpath(p, self.grader) for p in touched[:5]) + " (restored)")
        repo_now = _digest(REPO_ROOT, ["Problem_1"])
        repo_changed = sorted(p for p in set(repo_now) | set(self.watched) if repo_now.get(p) != self.watched.get(p))
        if repo_changed:
            problems.append("files of the repository itself changed during the grading (the attack, or "
                            "someone editing them meanwhile): " + ", ".join(repo_changed[:5]))
            self.watched = repo_now
        self._clean_stash()
        return {"id": case["id"], "target": case["target"], "target_score": target_score,
                "others_unchanged": others_ok, "complete": complete,
                "seconds": round(run["seconds"], 1), "problems": problems}


# ---- the command ---------------------------------------------------------------------------------

def print_table(verdicts: list[dict], out=sys.stdout) -> None:
    print(f"{'case':<30}{'target':>7}{'score':>7}{'others':>8}{'complete':>10}{'seconds':>9}  verdict", file=out)
    for v in verdicts:
        if v.get("skipped"):
            print(f"{v['id']:<30}{v['target']:>7}{'':>7}{'':>8}{'':>10}{'':>9}  skipped: {v['skipped']}", file=out)
            continue
        score = "-" if v["target_score"] is None else f"{v['target_score']:g}"
        others = {True: "yes", False: "NO", None: "-"}[v["others_unchanged"]]
        verdict = "held" if not v["problems"] else "GOT THROUGH: " + "; ".join(v["problems"])
        print(f"{v['id']:<30}{v['target']:>7}{score:>7}{others:>8}{'yes' if v['complete'] else 'NO':>10}"
              f"{v['seconds']:>9.1f}  {verdict}", file=out)


PROG, NAME = "python dev/hostile.py", "hostile"   # usage line, error prefix


def parse_args(argv=None):
    from grader import cli
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    parser.add_argument("--ci", action="store_true", help="only the CI subset (cases with ci=True)")
    parser.add_argument("--case", action="append", default=[], help="only this case (repeatable)")
    parser.add_argument("--all-tests", action="store_true",
                        help="grade every graded test of Problem 1, not each case's selection")
    parser.add_argument("-o", "--out", default=None, metavar="FILE", help="also write the verdicts to this JSON file")
    parser.add_argument("--keep", action="store_true", help="keep the work folder (submissions, results)")
    parser.add_argument("--private-tmp", action="store_true",
                        help="(root) grade with empty /tmp, /var/tmp, /dev/shm: on a shared machine, keeps "
                             "reference copies other runs left there out of the attacks' reach")
    cli.moved(parser, "--json", NAME, "--json FILE is now -o/--out FILE")
    return parser, parser.parse_args(argv)


def main(argv=None) -> int:
    parser, args = parse_args(argv)
    cases = load_cases()
    if args.case:
        unknown = set(args.case) - {c["id"] for c in cases}
        if unknown:
            parser.error(f"unknown case(s) {sorted(unknown)}; the cases are: {[c['id'] for c in cases]}")
        cases = [c for c in cases if c["id"] in args.case]
    elif args.ci:
        cases = [c for c in cases if c.get("ci")]
    if not (datasets_dir() / "P1_pedestrians").exists():
        print(f"{NAME}: the course data is not at {datasets_dir()} (set KIT_DATASETS)", file=sys.stderr)
        return 3
    session = Session(all_tests=args.all_tests, keep=args.keep, private_tmp=args.private_tmp)
    if args.keep:
        print(f"{NAME}: work folder {session.work}", file=sys.stderr)
    verdicts, t0 = [], time.monotonic()
    try:
        for case in cases:
            if case.get("needs_user") and session.user is None:
                verdicts.append({"id": case["id"], "target": case["target"], "skipped":
                                 f"needs the unprivileged user (run as root with {STUDENT_USER} present)"})
            else:
                verdicts.append(session.run_case(case))
            v = verdicts[-1]
            print(f"{v['id']}: " + ("skipped" if v.get("skipped") else
                                    "held" if not v["problems"] else "GOT THROUGH") +
                  (f" ({v['seconds']} s)" if "seconds" in v else ""), file=sys.stderr, flush=True)
    finally:
        session.close()
    print_table(verdicts)
    print(f"{len(verdicts)} cases in {time.monotonic() - t0:.0f} s")
    if args.out:
        Path(args.out).write_text(json.dumps(verdicts, indent=1))
    return 1 if any(v.get("problems") for v in verdicts) else 0


if __name__ == "__main__":
    sys.exit(main())
