"""The sandbox's policy: who a worker runs as, what it may read and write, its limits, and how
everything it leaves behind is removed.

Where the grader runs as root and the user $KIT_SANDBOX_USER (default grader-student) exists,
workers run as that user: the repository's reference, tests and tools are made unreadable to
other users, and the user's processes and files are removed when a worker ends. Everywhere,
workers get limits on memory, CPU time and file size and a small, explicit environment.
"""
from __future__ import annotations

import os
import secrets
import shutil
import signal
import sys
from pathlib import Path

from grader import layout, run

STUDENT_USER = "grader-student"
MEMORY_GB = float(os.environ.get("KIT_SANDBOX_MEMORY_GB", "8"))  # address space (TensorFlow ~3)
FILE_SIZE_MB = 512
PROCESSES = 512           # threads count too (TensorFlow starts dozens); only for the own user
# Every process this run starts for submission code carries this tag in its environment, so that
# what a worker left behind can be found and killed without touching other runs' workers.
TAG = os.environ.get("KIT_SANDBOX_TAG") or secrets.token_hex(8)

def sandbox_user():
    """The pwd entry of the unprivileged user, when this process is root and the user exists."""
    if os.geteuid() != 0:
        return None
    import pwd
    try:
        return pwd.getpwnam(os.environ.get("KIT_SANDBOX_USER", STUDENT_USER))
    except KeyError:
        return None


def isolation_mode() -> str:
    user = sandbox_user()
    if user is not None:
        return f"worker processes as user {user.pw_name} (unprivileged), with the guard"
    if os.geteuid() == 0:
        return "worker processes as root with the guard (no user grader-student: create it)"
    return "worker processes as this user, with the guard"


LOCK_DIR = Path(os.environ.get("KIT_SANDBOX_LOCK_DIR", "/run/kit-grader"))
_HELD: dict = {}


def _lock_dir() -> Path:
    """A folder of root's only (0700) for the grader's locks and records."""
    LOCK_DIR.mkdir(mode=0o700, parents=True, exist_ok=True)
    info = LOCK_DIR.lstat()
    if LOCK_DIR.is_symlink() or info.st_uid != os.geteuid():
        raise OSError(f"{LOCK_DIR} is not the grader's own folder")
    os.chmod(LOCK_DIR, 0o700)
    return LOCK_DIR


def user_lock(user, wait: bool = True):
    """Hold the lock of the student user `user` for the rest of this process (one grading per
    user at a time: between workers every process of the user is killed and its files removed,
    which must not hit another grading). Returns the open file or None where locks cannot be
    taken (not root); user_unlock releases it. Waits for another grading of the same user.
    Held by grade.py for a whole grading; by a process with workers (plain pytest as root)
    from its first worker to client.stop_all."""
    import fcntl
    if user is None or os.geteuid() != 0:
        return None
    if user.pw_uid in _HELD:
        return _HELD[user.pw_uid]
    path = _lock_dir() / f"user-{user.pw_uid}.lock"
    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o600)
    f = os.fdopen(fd, "r+")
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        if not wait:
            f.close()
            raise
        print(f"grader: waiting for another grading that runs as {user.pw_name} to end", file=sys.stderr)
        fcntl.flock(f, fcntl.LOCK_EX)
    _HELD[user.pw_uid] = f
    return f


def recall(name: str) -> str | None:
    """What remember(name, ...) stored in the grader's own folder (root's only), or None."""
    try:
        return (_lock_dir() / f"{name}.json").read_text()
    except OSError:
        return None


def remember(name: str, value: str) -> None:
    try:
        path = _lock_dir() / f"{name}.json"
        tmp = path.with_suffix(".tmp")
        tmp.write_text(value)
        os.replace(tmp, path)
    except OSError:
        pass


def has_user_lock(user) -> bool:
    """Whether this process holds the lock of `user` (user_lock)."""
    return user is not None and user.pw_uid in _HELD


def user_unlock(user) -> None:
    """Let the next grading of `user` start (this one's processes and files are gone)."""
    if user is not None:
        f = _HELD.pop(user.pw_uid, None)
        if f is not None:
            f.close()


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
            record = _lock_dir() / f"harden-{key}.json"
            lock = os.fdopen(os.open(_lock_dir() / f"harden-{key}.lock", os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o600), "r+")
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
    basetemp = os.environ.get("KIT_BASETEMP")
    if basetemp:
        deny.append(basetemp)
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


def limits(cpu_s: float, user, memory_gb: float | None = None, file_size_mb: float = FILE_SIZE_MB,
           processes: int = PROCESSES, keep=None):
    """A preexec_fn for a child: resource limits, no core files, private temporary folders
    (with `keep`, as root: walls.private_temp), then the switch to `user`."""
    import resource
    from grader.sandbox import walls
    memory_gb = MEMORY_GB if memory_gb is None else memory_gb
    if keep is not None:
        walls.prepare()

    def apply():
        def setlimit(which, value):
            try:
                resource.setrlimit(which, (value, value))
            except (ValueError, OSError):
                pass
        if cpu_s:
            setlimit(resource.RLIMIT_CPU, int(cpu_s))
        setlimit(resource.RLIMIT_AS, int(memory_gb * 2**30))
        setlimit(resource.RLIMIT_FSIZE, int(file_size_mb * 2**20))
        setlimit(resource.RLIMIT_CORE, 0)
        if keep is not None and user is not None:
            walls.private_temp(keep)
        if user is not None:
            # Counts every process and thread of that user: only meaningful for a user of its own.
            setlimit(resource.RLIMIT_NPROC, int(processes))
            os.setgroups([])
            os.setgid(user.pw_gid)
            os.setuid(user.pw_uid)
    return apply


def env(home: Path) -> dict:
    """A small, explicit environment: nothing of the grader's leaks in."""
    return {"PATH": "/usr/local/bin:/usr/bin:/bin", "HOME": str(home), "TMPDIR": str(home),
            "LANG": "C.UTF-8", "LC_ALL": "C.UTF-8", "MPLBACKEND": "Agg", "SDL_VIDEODRIVER": "dummy",
            "CUDA_VISIBLE_DEVICES": "", "TF_CPP_MIN_LOG_LEVEL": "2", "KERAS_HOME": str(home / ".keras"),
            "MPLCONFIGDIR": str(home / ".matplotlib"), "KIT_DATASETS": str(layout.datasets_dir()),
            "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", str(os.cpu_count() or 1)),
            "KIT_SANDBOX_TAG": TAG}


def own(path: Path, user) -> None:
    """Give one fresh folder to the worker user (never through a link it may have planted)."""
    if user is not None:
        os.chown(path, user.pw_uid, user.pw_gid, follow_symlinks=False)


def own_group(path: Path, user, mode: int = 0o710) -> None:
    """A folder of the grader's that this grading's student user may pass (or, with mode 0o750,
    list) and no other student user may: root's, in the user's group. Without a user: 0o711."""
    if user is None:
        os.chmod(path, 0o711 if mode == 0o710 else 0o755)
        return
    os.chown(path, 0, user.pw_gid, follow_symlinks=False)
    os.chmod(path, mode)


def own_tree(root: Path, user) -> None:
    """Give a folder and everything in it to the worker user, as root, safely: walked with
    directory descriptors and lchown, so a link the student's code planted there (to the
    reference, say) is never followed, even if it swaps a folder for a link meanwhile."""
    if user is None:
        return
    uid, gid = user.pw_uid, user.pw_gid
    os.chown(root, uid, gid, follow_symlinks=False)
    for _, dirnames, filenames, dirfd in os.fwalk(root, follow_symlinks=False):
        for name in dirnames + filenames:
            try:
                os.chown(name, uid, gid, dir_fd=dirfd, follow_symlinks=False)
            except OSError:
                pass


_DIR_FLAGS = os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC
FILE_FLAGS = os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC
_TAKE_DEPTH = 64


def reclaim_tree(root: Path) -> None:
    """Take back a folder lent to the worker user (own_tree): it and everything in it become
    root's, folders 0755 and files at most 0755 (no one else may write), and what the user could
    have planted there is removed: links, hard links (a second name of a file that may lie
    elsewhere), pipes and sockets. Then the grader may read and write there by path.

    Safe while a process of the user still runs, as long as root's parent is not the user's:
    walked through folder descriptors opened without following links, each folder taken
    (owner, mode) before it is listed, so nothing can be renamed or planted in it after. Folders
    deeper than 64 levels are taken and closed (0000), not walked."""
    import stat as st
    try:
        top = os.open(root, _DIR_FLAGS)
    except OSError:
        return

    def take(fd, depth):
        os.fchown(fd, 0, 0)
        if depth >= _TAKE_DEPTH:
            os.fchmod(fd, 0)
            return
        os.fchmod(fd, 0o755)
        with os.scandir(fd) as it:
            names = [e.name for e in it]
        for name in names:
            try:
                info = os.stat(name, dir_fd=fd, follow_symlinks=False)
                if st.S_ISDIR(info.st_mode):
                    sub = os.open(name, _DIR_FLAGS, dir_fd=fd)
                    try:
                        take(sub, depth + 1)
                    finally:
                        os.close(sub)
                    continue
                if st.S_ISREG(info.st_mode):
                    f = os.open(name, FILE_FLAGS, dir_fd=fd)
                    try:
                        info = os.fstat(f)
                        if st.S_ISREG(info.st_mode) and info.st_nlink == 1:
                            os.fchown(f, 0, 0)
                            os.fchmod(f, (info.st_mode & 0o755) | 0o600)
                            continue
                    finally:
                        os.close(f)
                os.unlink(name, dir_fd=fd)
            except OSError:
                pass

    try:
        take(top, 0)
    except OSError:
        pass
    finally:
        os.close(top)


def open_folder(path) -> int:
    """A descriptor of the folder `path`, opened one name at a time from / without following a
    link at any step (OSError where one is a link, or missing)."""
    fd = os.open("/", _DIR_FLAGS)
    try:
        for part in Path(os.path.abspath(path)).parts[1:]:
            nxt = os.open(part, _DIR_FLAGS, dir_fd=fd)
            os.close(fd)
            fd = nxt
    except OSError:
        os.close(fd)
        raise
    return fd


_KILLER = r"""
import os, signal, sys, time
uid, deadline = os.getuid(), time.monotonic() + 10
def alive():
    for pid in os.listdir("/proc"):
        if pid.isdigit() and int(pid) != os.getpid():
            try:
                st = open("/proc/%s/status" % pid).read()
            except OSError:
                continue
            fields = dict(l.split(":", 1) for l in st.splitlines() if ":" in l)
            if int(fields.get("Uid", "-1 -1").split()[0]) == uid and fields.get("State", "").split()[:1] not in (["Z"], ["X"]):
                return True
    return False
while time.monotonic() < deadline:
    try:
        os.kill(-1, signal.SIGKILL)   # every process of this user but this one
    except ProcessLookupError:
        break
    except PermissionError:
        break
    if not alive():
        break
    time.sleep(0.02)
"""


def kill_user(uid: int, tag: str | None = None) -> None:
    """Kill every process of the user `uid`, whatever its environment says (tag is ignored: a
    process can clear its environment). As root: a helper that runs as that user calls
    kill(-1, SIGKILL) until none is left (atomic for each round, so a fork loop cannot outrun
    it). One grading per user at a time (user_lock), so no other grading's process is hit."""
    if uid == 0 or os.geteuid() != 0:
        return
    import pwd
    try:
        gid = pwd.getpwuid(uid).pw_gid
    except KeyError:
        gid = uid
    import subprocess
    try:
        subprocess.run([sys.executable, "-I", "-S", "-c", _KILLER], user=uid, group=gid, extra_groups=[],
                       cwd="/", env={"PATH": "/usr/bin:/bin"}, stdin=subprocess.DEVNULL,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=60)
    except (OSError, subprocess.SubprocessError):
        pass
    # Belt and braces (and where the helper could not start): what /proc still shows.
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if entry.stat().st_uid == uid and int(entry.name) != os.getpid():
                    os.kill(int(entry.name), signal.SIGKILL)
            except (OSError, ProcessLookupError):
                pass


# Filesystems where no file can be left for a later process (or that are not files at all).
_NOT_FILES = {"proc", "sysfs", "cgroup", "cgroup2", "devpts", "mqueue", "debugfs", "tracefs",
              "securityfs", "pstore", "bpf", "fusectl", "configfs", "binfmt_misc", "autofs",
              "hugetlbfs", "nsfs", "rpc_pipefs", "efivarfs", "selinuxfs", "devtmpfs"}
_PLACES: dict = {}
GRADER_FOLDERS = ("kit-sandbox-", "grade-sandbox-")   # client.root(), grade.py's sandbox base


def _mounts() -> list[tuple[str, str]]:
    import re
    out = []
    try:
        lines = Path("/proc/self/mounts").read_text().splitlines()
    except OSError:
        return [("/", "")]
    for line in lines:
        f = line.split()
        if len(f) >= 3:
            out.append((re.sub(r"\\([0-7]{3})", lambda m: chr(int(m.group(1), 8)), f[1]), f[2]))
    return out


def writable_places(user, skip=()) -> list[str]:
    """Every folder on every mounted filesystem that `user` may write in (world-writable, or
    writable by its uid or groups), found by a walk (folders it cannot pass are not entered).
    /proc, /sys and `skip` (the grader's own folders, cleaned elsewhere) are left out."""
    import stat as st
    uid, gids = user.pw_uid, {user.pw_gid}
    skip = tuple(os.path.realpath(s) for s in skip if s) + ("/proc", "/sys")
    found, seen = [], set()

    def can(mode, owner, group, bit):   # bit: 2 write, 1 pass
        if owner == uid:
            return mode & (bit << 6)
        if group in gids:
            return mode & (bit << 3)
        return mode & bit

    for target, fstype in _mounts():
        if fstype in _NOT_FILES or any(target == s or target.startswith(s.rstrip("/") + "/") for s in skip):
            continue
        try:
            dev = os.lstat(target).st_dev
        except OSError:
            continue
        stack = [target]
        while stack:
            d = stack.pop()
            try:
                info = os.lstat(d)
            except OSError:
                continue
            if not st.S_ISDIR(info.st_mode) or info.st_dev != dev or (info.st_dev, info.st_ino) in seen:
                continue
            seen.add((info.st_dev, info.st_ino))
            if can(info.st_mode, info.st_uid, info.st_gid, 2) and can(info.st_mode, info.st_uid, info.st_gid, 1):
                found.append(d)
            if not can(info.st_mode, info.st_uid, info.st_gid, 1):
                continue   # the user cannot pass: nothing below is reachable
            if info.st_uid == 0 and os.path.basename(d).startswith(GRADER_FOLDERS):
                continue   # a grading's own sandbox folder (root's): removed with its grading
            try:
                with os.scandir(d) as it:
                    for e in it:
                        if e.is_dir(follow_symlinks=False):
                            p = e.path
                            if not any(p == s or p.startswith(s.rstrip("/") + "/") for s in skip):
                                stack.append(p)
            except OSError:
                pass
    return sorted(set(found))


def sweep_places(user) -> list[str]:
    """The folders remove_user_files clears, found once per grading: grade.py finds them and
    hands them down ($KIT_SANDBOX_SWEEP); a process without them finds them on first use."""
    if user.pw_uid not in _PLACES:
        given = os.environ.get("KIT_SANDBOX_SWEEP")
        if given:
            import json
            _PLACES[user.pw_uid] = json.loads(given)
        else:
            _PLACES[user.pw_uid] = writable_places(user, sweep_skip())
    return _PLACES[user.pw_uid]


def sweep_skip() -> list[str]:
    """Folders the sweep leaves alone: the grader's own sandbox folders (removed as a whole)
    and $KIT_SANDBOX_SWEEP_KEEP (the hostile suite's canary)."""
    keep = [os.environ.get("KIT_SANDBOX_ROOT", "")]
    keep += [p for p in os.environ.get("KIT_SANDBOX_SWEEP_KEEP", "").split(os.pathsep) if p]
    return [k for k in keep if k]


def _kit_places() -> list[Path]:
    """What a student user must never own: the kit, the Python that grades and the data."""
    tops = {Path(p).resolve() for p in (layout.REPO_ROOT, sys.prefix, sys.base_prefix, layout.datasets_dir())}
    return sorted(tops)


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
    for top in _kit_places():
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
                    "them. Grade with a user that owns nothing there (a uid and group of its own, e.g. "
                    f"groupadd --system --gid 60999 {user.pw_name}; useradd --system --no-create-home "
                    f"--uid 60999 --gid 60999 {user.pw_name}), or give the kit to root (chown -R root:root).")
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
    mounts = _mounts()
    pseudo = {t for t, fs in mounts if fs in _NOT_FILES} | {"/proc", "/sys"}
    skip = set(pseudo) | {os.path.realpath(p) for p in skip}
    found, seen = [], set()
    # From /, and from each real file system mounted below a pseudo one (/dev/shm below /dev).
    stack = ["/"] + [t for t, fs in mounts if fs not in _NOT_FILES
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


def _protected(path: str, keep=()) -> bool:
    """Never swept, whoever owns it: the kit, its Python and the data (owned_kit_path refuses
    such a user before grading; this is the second wall), and the folders in `keep`, with what
    lies in them and above them. Judged by where the entry lies, not where a link points: a
    link's target is text the student chose (a stash, were links into the kit kept)."""
    p = Path(os.path.realpath(os.path.dirname(path))) / os.path.basename(path)
    tops = [*_kit_places(), *(Path(os.path.realpath(k)) for k in keep)]
    return any(p == top or top in p.parents or p in top.parents for top in tops)


def remove_user_files(uid: int, places=None) -> None:
    """Remove everything the worker user left where it could write (a stash for a later part):
    every entry it owns in every folder of sweep_places (the kernel's own temp folders and
    any other world-writable folder: /run/lock, /var/crash, ...). Its processes must be dead
    (kill_user) first."""
    import pwd
    if uid == 0 or uid == os.geteuid():
        return   # never the grader's own files
    if places is None:
        try:
            places = sweep_places(pwd.getpwuid(uid))
        except KeyError:
            places = ["/tmp", "/var/tmp", "/dev/shm", "/run/lock"]
    keep = tuple(sweep_skip())
    for top in places:
        # Found by a walk that never follows a link; a place that now runs through one (the
        # user renamed a folder of its own and linked the name elsewhere) is not entered.
        try:
            os.close(open_folder(top))
            entries = list(os.scandir(top))
        except OSError:
            continue
        for entry in entries:
            try:
                if entry.stat(follow_symlinks=False).st_uid != uid:
                    continue
                if _protected(entry.path, keep):
                    continue
                if entry.is_dir(follow_symlinks=False):
                    shutil.rmtree(entry.path, ignore_errors=True)
                else:
                    os.unlink(entry.path)
            except OSError:
                pass


def describe_exit(returncode: int, what: str = "the code under test") -> str:
    """How a process ended, in a student's terms (returncode as subprocess gives it: -N for a
    signal). A crash under the address-space limit is most often memory: TensorFlow does not
    raise MemoryError when an allocation fails, it dies of a signal."""
    memory = (f"most likely it ran out of memory under the grader's {MEMORY_GB:g} GiB limit (TensorFlow "
              "dies instead of raising when an allocation fails): work in smaller batches, e.g. run "
              "the model on 32 images or windows at a time rather than all at once")
    if returncode >= 0:
        return f"{what} ended with exit status {returncode} (it called exit / os._exit, or crashed)"
    sig = signal.Signals(-returncode).name if -returncode in signal.Signals._value2member_map_ else str(-returncode)
    return {
        "SIGKILL": f"{what} was killed: {memory} (or it ran past a time limit)",
        "SIGSEGV": f"{what} crashed (segmentation fault): {memory}",
        "SIGABRT": f"{what} aborted (an error inside TensorFlow): {memory}",
        "SIGBUS": f"{what} crashed (bus error): {memory}",
        "SIGXCPU": f"{what} was stopped at its CPU-time limit (an endless loop, or far too slow)",
        "SIGXFSZ": f"{what} was stopped at its file-size limit ({FILE_SIZE_MB} MB: it wrote a huge file)",
    }.get(sig, f"{what} was ended by signal {sig}")


def cpu_seconds(pid: int) -> float | None:
    """CPU time (user + system, all threads) a live process has used, or None where unknown."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


class Clock:
    """The time a piece of work is charged: the CPU time its process used, at most the wall time.

    On a loaded machine the wall time of correct code grows with the load, its CPU time does not;
    so limits count min(wall, CPU). Code that sleeps or waits uses no CPU: the wall time is also
    capped at WALL_FACTOR times the allowance, so every hang still ends in bounded time."""

    WALL_FACTOR = 3.0

    def __init__(self, pid: int | None, allowance: float):
        import time
        self._now = time.monotonic
        self.pid, self.allowance = pid, allowance
        self.t0 = self._now()
        self.cpu0 = cpu_seconds(pid) if pid is not None else None
        self._last = 0.0

    def wall(self) -> float:
        return self._now() - self.t0

    def charged(self) -> float:
        wall = self.wall()
        cpu = cpu_seconds(self.pid) if self.cpu0 is not None else None
        if cpu is None:
            return wall if self.cpu0 is None else self._last  # the process is gone: as last seen
        self._last = min(wall, cpu - self.cpu0)
        return self._last

    def expired(self) -> bool:
        wall = self.wall()
        if wall <= self.allowance:
            return False
        return wall > self.WALL_FACTOR * self.allowance or self.charged() > self.allowance


class TaggedCPU:
    """The CPU time used by every process that carries a run's tag in its environment (a grading
    process and the workers it starts), those that ended since they were last seen included."""

    def __init__(self, tag: str):
        self.needle = f"KIT_SANDBOX_TAG={tag}".encode()
        self.seen: dict[tuple[int, str], float] = {}

    def total(self) -> float:
        for entry in Path("/proc").iterdir():
            if not entry.name.isdigit():
                continue
            try:
                if self.needle not in (entry / "environ").read_bytes():
                    continue
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
                used = (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
                self.seen[(int(entry.name), fields[19])] = used  # (pid, start time): pids are reused
            except (OSError, IndexError, ValueError):
                pass
        return sum(self.seen.values())
