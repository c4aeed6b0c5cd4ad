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


def harden_repository() -> None:
    """As root, with a worker user: the reference, the tests and the tools become unreadable to
    other users (the repository itself stays passable, for a virtual environment inside it)."""
    keep = {Path(sys.prefix).resolve()}
    repo = layout.REPO_ROOT
    for entry in repo.iterdir():
        if any(entry.resolve() == k or k.is_relative_to(entry.resolve()) for k in keep):
            continue
        try:
            mode = entry.lstat().st_mode
            if not entry.is_symlink():
                os.chmod(entry, mode & ~0o007)
        except OSError:
            pass
    try:
        os.chmod(repo, (repo.stat().st_mode & ~0o007) | 0o001)
    except OSError:
        pass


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


def limits(cpu_s: float, user, memory_gb: float | None = None, file_size_mb: float = FILE_SIZE_MB,
           processes: int = PROCESSES):
    """A preexec_fn for a child: resource limits, no core files, then the switch to `user`."""
    import resource
    memory_gb = MEMORY_GB if memory_gb is None else memory_gb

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


def kill_user(uid: int, tag: str | None = TAG) -> None:
    """Kill the processes of `uid` that carry `tag` (every one of them with tag=None)."""
    needle = f"KIT_SANDBOX_TAG={tag}".encode() if tag else None
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if entry.stat().st_uid != uid or int(entry.name) == os.getpid():
                    continue
                if needle is not None and needle not in (entry / "environ").read_bytes():
                    continue
                os.kill(int(entry.name), signal.SIGKILL)
            except (OSError, ProcessLookupError):
                pass


def remove_user_files(uid: int) -> None:
    """What the worker user left in the shared temporary folders (a stash for a later part)."""
    for top in ("/tmp", "/var/tmp", "/dev/shm"):
        try:
            entries = list(os.scandir(top))
        except OSError:
            continue
        for entry in entries:
            try:
                if entry.stat(follow_symlinks=False).st_uid != uid:
                    continue
                if entry.is_dir(follow_symlinks=False):
                    shutil.rmtree(entry.path, ignore_errors=True)
                else:
                    os.unlink(entry.path)
            except OSError:
                pass




def root_user():
    import pwd
    return pwd.getpwuid(0)
