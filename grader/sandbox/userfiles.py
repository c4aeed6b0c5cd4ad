"""Files and folders the student user may touch: lending a folder and taking it back without
following a link it planted, the places it may write on this machine, and removing what it left."""
from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

from grader import layout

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


# Filesystems where no file can be left for a later process (or that are not files at all).
NOT_FILES = {"proc", "sysfs", "cgroup", "cgroup2", "devpts", "mqueue", "debugfs", "tracefs",
              "securityfs", "pstore", "bpf", "fusectl", "configfs", "binfmt_misc", "autofs",
              "hugetlbfs", "nsfs", "rpc_pipefs", "efivarfs", "selinuxfs", "devtmpfs"}


_PLACES: dict = {}


GRADER_FOLDERS = ("kit-sandbox-", "grade-sandbox-")   # processes.root(), the runner's sandbox base


def mounts() -> list[tuple[str, str]]:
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
    skipped = {s.rstrip("/") or "/" for s in skip}
    found, seen = [], set()

    def can(mode, owner, group, bit):   # bit: 2 write, 1 pass
        if owner == uid:
            return mode & (bit << 6)
        if group in gids:
            return mode & (bit << 3)
        return mode & bit

    for target, fstype in mounts():
        if fstype in NOT_FILES or any(target == s or target.startswith(s.rstrip("/") + "/") for s in skip):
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
                        # (d lies outside every skipped folder: a child lies inside one only if it is one)
                        if e.is_dir(follow_symlinks=False) and e.path not in skipped:
                            stack.append(e.path)
            except OSError:
                pass
    return sorted(set(found))


def sweep_places(user) -> list[str]:
    """The folders remove_user_files clears, found once per grading: the grading finds them and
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


def _protected(path: str, keep=()) -> bool:
    """Never swept, whoever owns it: the kit, its Python and the data (owned_kit_path refuses
    such a user before grading; this is the second wall), and the folders in `keep`, with what
    lies in them and above them. Judged by where the entry lies, not where a link points: a
    link's target is text the student chose (a stash, were links into the kit kept)."""
    p = Path(os.path.realpath(os.path.dirname(path))) / os.path.basename(path)
    tops = [*kit_places(), *(Path(os.path.realpath(k)) for k in keep)]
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


def kit_places() -> list[Path]:
    """What a student user must never own: the kit, the Python that grades and the data."""
    tops = {Path(p).resolve() for p in (layout.REPO_ROOT, sys.prefix, sys.base_prefix, layout.datasets_dir())}
    return sorted(tops)
