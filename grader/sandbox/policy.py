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
