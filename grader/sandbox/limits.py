"""The limits of a child process (memory, CPU, file size, processes), its small environment,
how it ended in a student's terms, and the one clock rule: CPU time, at most the wall time,
with a wall cap."""
from __future__ import annotations

import os
import signal
from pathlib import Path

from grader import layout
from grader.sandbox.accounts import TAG

# The limits of every process that runs submission code, and of the grading's test processes.
# grade's --memory-limit-gb, --file-size-limit-mb and --process-limit set them for a grading
# (they reach the workers through these variables of the test process's environment).
MEMORY_GB = float(os.environ.get("KIT_SANDBOX_MEMORY_GB", "8"))        # address space (TensorFlow ~3)
FILE_SIZE_MB = float(os.environ.get("KIT_SANDBOX_FILE_SIZE_MB", "512"))
PROCESSES = int(os.environ.get("KIT_SANDBOX_PROCESSES", "512"))         # of the student user, threads too
WALL_FACTOR = 3.0   # every CPU-time limit is also a wall-time limit of this many times its value
# What one worker or script may keep in its folders (its home, the folders lent to it, a
# script's kit copy): the folders are on the machine's disk, so a watchdog (DiskWatch) measures
# them and stops the process past either bound.
DISK_MB = float(os.environ.get("KIT_SANDBOX_DISK_MB", "2048"))
DISK_FILES = int(os.environ.get("KIT_SANDBOX_DISK_FILES", "20000"))


class DiskWatch:
    """The size and file count of a process's writable folders, measured at most once a second
    (a walk that stops as soon as a bound is passed, so it costs little however much was
    written). `over()` is None, or what was passed, in a student's words."""

    def __init__(self, folders, max_mb: float | None = None, max_files: int | None = None, every: float = 1.0):
        import time
        self.folders = list(folders)
        self.max_bytes = (DISK_MB if max_mb is None else max_mb) * 2 ** 20
        self.max_files = DISK_FILES if max_files is None else max_files
        self.every, self._now, self._last = every, time.monotonic, float("-inf")

    def limits_text(self) -> str:
        return f"{self.max_bytes / 2 ** 20:g} MiB and {self.max_files} files"

    def over(self, force: bool = False) -> str | None:
        if not force and self._now() - self._last < self.every:
            return None
        self._last = self._now()
        size = files = 0
        stack = [str(f) for f in self.folders]
        while stack:
            try:
                with os.scandir(stack.pop()) as entries:
                    for entry in entries:
                        files += 1
                        try:
                            info = entry.stat(follow_symlinks=False)
                        except OSError:
                            continue
                        size += max(info.st_size, getattr(info, "st_blocks", 0) * 512)
                        if entry.is_dir(follow_symlinks=False):
                            stack.append(entry.path)
                        if size > self.max_bytes:
                            return f"more than {self.max_bytes / 2 ** 20:g} MiB"
                        if files > self.max_files:
                            return f"more than {self.max_files} files and folders"
            except OSError:
                continue   # gone, or not a folder
        return None


def preexec(cpu_s: float, user, memory_gb: float | None = None, file_size_mb: float = FILE_SIZE_MB,
           processes: int = PROCESSES, keep=None):
    """A preexec_fn for a child: resource limits, no core files, private temporary folders
    (with `keep`, as root: walls.private_temp), then the switch to `user`."""
    import resource
    from grader.sandbox.worker import walls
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
            # The probes' networks and batches are small: TensorFlow's thread pools cost more CPU
            # (threads that spin waiting for work) than they save in time.
            "TF_NUM_INTRAOP_THREADS": "1", "TF_NUM_INTEROP_THREADS": "1",
            "KIT_SANDBOX_TAG": TAG}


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


def exceeded(wall: float, cpu, allowance: float) -> bool:
    """The one clock rule: work is over its allowance when its CPU time is (a loaded machine slows
    correct code on the clock, not on the CPU), and in any case at WALL_FACTOR times it on the
    clock (code that sleeps or waits uses no CPU). `cpu` is a function giving the CPU seconds,
    called only when needed; where it gives None (no /proc, as on macOS) the wall time counts."""
    if wall <= allowance:
        return False
    if wall > WALL_FACTOR * allowance:
        return True
    used = cpu()
    return (wall if used is None else used) > allowance


def _fields(pid) -> list[str]:
    """/proc/PID/stat after the command name (which may hold spaces and parentheses)."""
    return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()


def _stat(pid) -> tuple[float, str]:
    """(CPU seconds of user + system, all threads; start time) of a live process from /proc."""
    fields = _fields(pid)
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK"), fields[19]


def running(pid: int) -> bool:
    """Whether the process is alive (not gone, not a zombie waiting for its parent)."""
    try:
        return _fields(pid)[0] not in ("Z", "X")
    except (OSError, IndexError):
        return False


def cpu_seconds(pid: int) -> float | None:
    """CPU time a live process has used, or None where unknown (ended, or no /proc)."""
    try:
        return _stat(pid)[0]
    except (OSError, IndexError, ValueError):
        return None


class Clock:
    """The time a piece of work is charged: the CPU time its process used, at most the wall time.

    Limits count min(wall, CPU), with the wall cap of `exceeded`."""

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
        return exceeded(self.wall(), self.charged, self.allowance)


class TaggedCPU:
    """The CPU time used by every process that carries a run's tag in its environment (a grading
    process and the workers it starts), those that ended since they were last seen included."""

    def __init__(self, tag: str):
        self.needle = f"KIT_SANDBOX_TAG={tag}".encode()
        self.seen: dict[tuple[int, str], float] = {}
        self.others: set[tuple[int, str]] = set()  # processes without the tag, by (pid, start)

    def total(self) -> float | None:
        """The CPU seconds, or None where processes cannot be read (no /proc: macOS). A process's
        environment (a read of its memory) is read once; its stat at every call."""
        try:
            entries = [e for e in os.listdir("/proc") if e.isdigit()]
        except OSError:
            return None
        for pid in entries:
            try:
                used, started = _stat(pid)
                key = (int(pid), started)  # pids are reused: a process is its pid and start time
                if key in self.others:
                    continue
                if key not in self.seen:
                    try:
                        tagged = self.needle in Path(f"/proc/{pid}/environ").read_bytes()
                    except OSError:  # gone, or another user's: not one of ours
                        tagged = False
                    if not tagged:
                        self.others.add(key)
                        continue
                self.seen[key] = used
            except (OSError, IndexError, ValueError):
                pass
        return sum(self.seen.values())
