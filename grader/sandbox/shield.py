"""Keeping the reference out of the student user's reach: the repository hardened while grading,
what a worker may and may not read, checks that the user owns nothing of the kit, and the search
for other readable copies of the reference on the machine."""
from __future__ import annotations

import os
import sys
from pathlib import Path

from grader import layout, run
from grader.sandbox.userfiles import GRADER_FOLDERS, NOT_FILES, kit_places, mounts
from grader.sandbox.accounts import lock_dir

_HARDENED: dict = {}   # repository -> (shared lock, record of its modes)


def harden_repository(repo: Path | None = None) -> None:
    """As root, with a worker user: the reference, the tests and the tools of `repo` (this kit by
    default) become unreadable to other users (the repository itself stays passable, for a
    virtual environment inside it). Undone when the last process that hardened this repository
    ends (restore_repository, at exit): the first records the modes it found (in a root-only
    file), each holds a shared lock while it grades, and the one that can take the lock alone
    puts the modes back."""
    import fcntl
    import hashlib
    import json
    repo = Path(repo or layout.REPO_ROOT)
    name = str(repo.resolve())
    record = lock = None
    if name not in _HARDENED:
        try:
            key = hashlib.sha256(name.encode()).hexdigest()[:16]
            record = lock_dir() / f"harden-{key}.json"
            lock = os.fdopen(os.open(lock_dir() / f"harden-{key}.lock", os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o600), "r+")
            fcntl.flock(lock, fcntl.LOCK_SH)
        except OSError:
            record = lock = None
    modes = {}
    keep = {Path(sys.prefix).resolve()}
    for entry in [*repo.iterdir(), repo]:
        if entry != repo and any(entry.resolve() == k or k.is_relative_to(entry.resolve()) for k in keep):
            continue
        try:
            if not entry.is_symlink():
                modes[str(entry)] = entry.lstat().st_mode & 0o7777
        except OSError:
            pass
    if record is not None:
        try:
            if not record.exists():   # modes of another hardening still in force: keep the first's
                record.write_text(json.dumps(modes))
        except OSError:
            pass
        if not _HARDENED:
            import atexit
            atexit.register(restore_repository)
        _HARDENED[name] = (lock, record)
    for entry_name, mode in modes.items():
        entry = Path(entry_name)
        try:
            if entry == repo:
                os.chmod(repo, (mode & ~0o007) | 0o001)
            else:
                os.chmod(entry, mode & ~0o007)
        except OSError:
            pass


def restore_repository() -> None:
    """Put back the modes harden_repository found, for each repository this process hardened,
    where no other grading of it is still running (it will, when it ends)."""
    import fcntl
    import json
    while _HARDENED:
        _, (lock, record) = _HARDENED.popitem()
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            lock.close()   # another grading still holds it: the last one restores
            continue
        try:
            for name, mode in json.loads(record.read_text()).items():
                try:
                    if not os.path.islink(name):
                        os.chmod(name, mode)
                except OSError:
                    pass
            record.unlink()
        except (OSError, ValueError):
            pass
        finally:
            lock.close()


def deny_read() -> list[str]:
    deny = [str(layout.REPO_ROOT), str(run.KIT_ROOT)]
    deny += [p for p in os.environ.get("KIT_SANDBOX_DENY", "").split(os.pathsep) if p]
    return deny


def allow_read() -> list[str]:
    allow = [sys.prefix, sys.base_prefix, sys.exec_prefix, str(layout.datasets_dir())]
    allow += [str(layout.REPO_ROOT / place) for place in layout.KIT_DATA_PLACES.values()
              if place != "Problem_1"]
    allow.append(str(layout.REPO_ROOT / "Problem_1" / "pedestrian_dataset.npz"))
    return [p for p in allow if p]


def keep_paths(*extra) -> list[str] | None:
    """What a process with private temporary folders still needs of them (walls.private_temp):
    the interpreter, the data, the repository (given data files), and `extra`. None (no private
    folders) with KIT_SANDBOX_PRIVATE_TMP=0: the tests of the sweep alone."""
    if os.environ.get("KIT_SANDBOX_PRIVATE_TMP") == "0":
        return None
    given = [p for p in os.environ.get("KIT_SANDBOX_SWEEP_KEEP", "").split(os.pathsep) if p]
    return [str(p) for p in (sys.prefix, sys.base_prefix, sys.exec_prefix, layout.datasets_dir(),
                             layout.REPO_ROOT, *given, *extra) if p]




def owned_kit_path(user) -> str | None:
    """Why `user` cannot be the student user, or None. A user that owns the kit, its Python or the
    data (or whose group may write there, or read the kit) could change the grader and read the
    reference, and clearing its files between parts would delete them. That happens when the
    user's uid is the one a checkout's files carry (e.g. a clone made by a host account with
    uid 999, and `useradd --system` handing out 999 again). Checked: each of those folders, what
    lies directly in them, and the kit's own folders' contents (a whole-tree walk costs seconds)."""
    uid, gids = user.pw_uid, {user.pw_gid, *os.getgrouplist(user.pw_name, user.pw_gid)}
    repo = layout.REPO_ROOT.resolve()
    paths = []
    for top in kit_places():
        paths.append(top)
        try:
            paths += sorted(top.iterdir())
        except OSError:
            pass
    for sub in ("grader", "tests", *(f"Problem_{n}" for n in layout.GRADED)):
        try:
            paths += sorted((repo / sub).rglob("*"))
        except OSError:
            pass
    for path in paths:
        try:
            info = os.lstat(path)
        except OSError:
            continue
        in_kit = path == repo or repo in path.parents
        why = ("owns" if info.st_uid == uid else
               "may write in" if info.st_gid in gids and info.st_mode & 0o020 else
               "may read" if in_kit and info.st_gid in gids and info.st_mode & 0o040 else None)
        if why:
            return (f"the student user '{user.pw_name}' (uid {uid}) {why} {path}: its code could change "
                    "the kit or read the reference, and clearing its files between parts would delete "
                    "them. Grade with a user that owns nothing there (a uid and group of its own: "
                    f"bash {layout.REPO_ROOT}/grader/autograder/add_student_user.sh {user.pw_name}2 "
                    f"{layout.REPO_ROOT} {sys.prefix} {layout.datasets_dir()}, then --run-as {user.pw_name}2), "
                    "or give the kit to root (chown -R root:root).")
    return None


# Run as the student user on the candidates the walk found: the kernel says which it may open.
_OPENS = r"""
import json, os, sys
for p in json.loads(sys.stdin.read()):
    try:
        os.close(os.open(p, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK))
    except OSError:
        continue
    print(json.dumps(p))
"""


def _walk_for(names: set, budget_s: float, skip=()) -> tuple[list[str], str | None]:
    """Regular files named one of `names` on every mounted file system, found by a walk as root
    (a student user cannot list a 0711 folder but can open a path inside it that it guesses):
    never through a link, pseudo file systems (/proc, /sys, /dev's) and `skip` left out, the
    grader's own sandbox folders too. Returns (paths, where the walk stopped when out of time)."""
    import stat as st
    import time
    t0 = time.monotonic()
    mounted = mounts()
    pseudo = {t for t, fs in mounted if fs in NOT_FILES} | {"/proc", "/sys"}
    skip = set(pseudo) | {os.path.realpath(p) for p in skip}
    found, seen = [], set()
    # From /, and from each real file system mounted below a pseudo one (/dev/shm below /dev).
    stack = ["/"] + [t for t, fs in mounted if fs not in NOT_FILES
                     and any(t.startswith(p.rstrip("/") + "/") for p in pseudo)]
    while stack:
        if time.monotonic() - t0 > budget_s:
            return found, stack[-1]
        d = stack.pop()
        try:
            info = os.lstat(d)
            if not st.S_ISDIR(info.st_mode) or (info.st_dev, info.st_ino) in seen:
                continue
            seen.add((info.st_dev, info.st_ino))
            if info.st_uid == 0 and os.path.basename(d).startswith(GRADER_FOLDERS):
                continue
            with os.scandir(d) as it:
                for e in it:
                    if e.is_dir(follow_symlinks=False):
                        if e.path not in skip:
                            stack.append(e.path)
                    elif e.name in names and e.is_file(follow_symlinks=False):
                        found.append(e.path)
        except OSError:
            continue
    return found, None


def readable_reference_copies(user, budget_s: float = 60.0) -> tuple[list[str], str | None]:
    """Copies of the reference elsewhere on this machine that `user` can read (another checkout,
    a submission of someone else's): graded files under Problem_N/ that hold solution code, and
    grader-only tests. Found by a walk as root (_walk_for), then each candidate opened as that
    user (its uid and group, as a worker runs: every folder above it passable, the file
    readable), so exactly the copies that user could open are named, behind folders it cannot
    list too. This kit is left out (it is closed while it grades). Returns (paths, where the
    walk stopped when out of time)."""
    import json
    import stat
    import subprocess
    import time
    from grader import regions, source
    names = {f"{m}.py" for mods in layout.GRADED.values() for m in mods} | {
        p.name for p in layout.TESTS.rglob("test_*_grading.py")}
    t0 = time.monotonic()
    repo = layout.REPO_ROOT.resolve()
    candidates, stopped = _walk_for(names, budget_s, skip=[repo])
    try:
        out = subprocess.run([sys.executable, "-I", "-S", "-c", _OPENS], input=json.dumps(candidates),
                             user=user.pw_uid, group=user.pw_gid, extra_groups=[], cwd="/", env={},
                             capture_output=True, text=True,
                             timeout=max(30.0, budget_s - (time.monotonic() - t0)) + 30).stdout
    except (OSError, subprocess.SubprocessError) as exc:
        return [], f"the check as {user.pw_name} failed ({exc})"
    found = []
    for line in out.splitlines():
        path = json.loads(line)
        if layout.GRADER_ONLY.search(Path(path).as_posix()):
            found.append(path)
            continue
        try:   # read as root, never through a link, at most 5 MB
            fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
            with os.fdopen(fd, "rb") as f:
                info = os.fstat(f.fileno())
                if not stat.S_ISREG(info.st_mode) or info.st_size > 5 * 2**20:
                    continue
                code = regions.solution_lines(source.decode(f.read(5 * 2**20)), path)
        except Exception:   # not a kit file (no regions, or not readable as source)
            continue
        if any(not line.startswith("raise NotImplementedError(") for line in code):
            found.append(path)
    return found, stopped


def copy_root(path: str) -> Path:
    """The folder to close for a reference copy: the kit above its Problem_N/ or tests/ folder
    (or that folder itself where the kit would be / or a shared temp folder), else the file's
    own folder."""
    p = Path(path)
    for folder in p.parents:
        if folder.name == "tests" or folder.name.startswith("Problem_"):
            try:
                shared = folder.parent.stat().st_mode & 0o1002
            except OSError:
                shared = True
            return folder if folder.parent == Path("/") or shared else folder.parent
    return p.parent


def copy_roots(copies: list[str]) -> dict[str, list[str]]:
    """{folder to close: the copies in it}, folders sorted (copy_root of each copy)."""
    roots: dict[str, list[str]] = {}
    for c in copies:
        roots.setdefault(str(copy_root(c)), []).append(c)
    return dict(sorted(roots.items()))
