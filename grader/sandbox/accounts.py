"""The student user the workers run as: who it is, one grading per user at a time (a lock),
the grader's own root-only records, and ending every process of the user."""
from __future__ import annotations

import os
import secrets
import signal
import sys
from pathlib import Path


STUDENT_USER = "grader-student"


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


def lock_dir() -> Path:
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
    Held by the grade command for a whole grading; by a process with workers (plain pytest as root)
    from its first worker to client.stop_all."""
    import fcntl
    if user is None or os.geteuid() != 0:
        return None
    if user.pw_uid in _HELD:
        return _HELD[user.pw_uid]
    path = lock_dir() / f"user-{user.pw_uid}.lock"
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
        return (lock_dir() / f"{name}.json").read_text()
    except OSError:
        return None


def remember(name: str, value: str) -> None:
    try:
        path = lock_dir() / f"{name}.json"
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
    try:
        entries = list(Path("/proc").iterdir())
    except OSError:  # no /proc (macOS): the helper's kill(-1) is all there is
        entries = []
    for entry in entries:
        if entry.name.isdigit():
            try:
                if entry.stat().st_uid == uid and int(entry.name) != os.getpid():
                    os.kill(int(entry.name), signal.SIGKILL)
            except (OSError, ProcessLookupError):
                pass
