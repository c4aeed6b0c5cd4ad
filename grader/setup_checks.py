"""Whether this machine can grade: the data sets, the tests, and the student user the workers run
as (it exists, owns nothing of the kit, can run this Python)."""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

from grader.layout import DATA, REPO_ROOT, datasets_dir
from grader.sandbox import accounts, limits, shield


STUDENT_USER = accounts.STUDENT_USER


class SetupError(Exception):
    """The grader's machine is not ready to grade (data set missing, tests do not collect)."""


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


def warn_of_other_copies(user) -> None:
    """--check-setup: other copies of the reference the student user could read while it runs a
    submission (a second checkout, other students' submissions). Not an error: the machine is
    the grader's to arrange, and the fix is a chmod."""
    copies, stopped = shield.readable_reference_copies(user)
    for root, paths in shield.copy_roots(copies).items():
        files = [os.path.relpath(c, root) for c in paths]
        print(f"grader: warning: the student user '{user.pw_name}' can read a copy of the reference in "
              f"{root} ({', '.join(files[:3])}{', ...' if len(files) > 3 else ''}): a submission's code could "
              f"read it while it is graded. Close it (chmod -R o-rwx {root}) or move it where that user "
              "cannot reach.", file=sys.stderr)
    if stopped:
        print(f"grader: warning: the look for other copies of the reference stopped at {stopped} "
              "(out of time); the rest of the disk was not searched.", file=sys.stderr)


def add_user_command(name: str) -> str:
    """How to create the student user `name`: with a uid that owns nothing of the kit, its Python
    or the data (plain `useradd --system` may hand out one that does)."""
    return (f"bash {REPO_ROOT / 'grader/autograder/add_student_user.sh'} {name} {REPO_ROOT} "
            f"{sys.prefix} {datasets_dir()}")


GUARD_ONLY = ("the student's code runs behind the worker guard only, which native code (TensorFlow's "
              "own file operations, say) can get past: for full isolation grade as root with the "
              f"user {STUDENT_USER} (Gradescope does; create it with: {add_user_command(STUDENT_USER)})")


def student_user(name: str | None):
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
                             f"with: {add_user_command(name)}; or leave out --run-as "
                             f"to run the workers as {STUDENT_USER})") from None
    try:
        return pwd.getpwnam(STUDENT_USER), None
    except KeyError:
        return None, (f"running as root and the user '{STUDENT_USER}' does not exist: the "
                      f"workers run as root; {GUARD_ONLY}")


def check_user(user) -> str | None:
    """None when the unprivileged user owns nothing of the kit and can run this Python (the
    workers' interpreter)."""
    owned = shield.owned_kit_path(user)
    if owned:
        return f"grader setup: {owned}"
    # The import below takes seconds: a success is remembered for this user and this exact
    # Python and packages (a later failure still shows, when the workers cannot start).
    key = json.dumps(_python_key(user))
    if accounts.recall(f"python-ok-{user.pw_uid}") == key:
        return None
    try:
        proc = subprocess.run([sys.executable, "-I", "-c", "import numpy, tensorflow"], cwd="/",
                              env={"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "HOME": "/",
                                   "TF_CPP_MIN_LOG_LEVEL": "3"},
                              capture_output=True, text=True, timeout=180,
                              preexec_fn=limits.preexec(180, user, limits.MEMORY_GB, 1, limits.PROCESSES))
    except (OSError, subprocess.SubprocessError) as exc:
        proc = argparse.Namespace(returncode=-1, stderr=str(exc))
    if proc.returncode != 0:
        return (f"grader setup: the user '{user.pw_name}' cannot run {sys.executable} with numpy and "
                f"TensorFlow ({proc.stderr.strip()[-300:]}); make the interpreter and its packages "
                "readable by other users (chmod o+rX on them and o+x on the folders above)")
    accounts.remember(f"python-ok-{user.pw_uid}", key)
    return None


def _python_key(user) -> list:
    """What check_user's success depends on: the user, the interpreter and where numpy and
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
