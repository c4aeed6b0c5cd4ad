"""Walls below the guard, as root on Linux: private temporary folders for one process (a mount
namespace), applied in a worker (or a script's process) before it switches to the student user.

Used on both sides: the zygote's forked workers call private_temp() (this module is copied into
the worker runtime), the trusted side calls it in a preexec_fn. Where the kernel refuses (not
root, no CAP_SYS_ADMIN, not Linux) it does nothing and says so by returning False: the sweep of
the user's files (userfiles.remove_user_files) is then the only wall.
"""
from __future__ import annotations

import os

TEMP_DIRS = ("/tmp", "/var/tmp", "/dev/shm", "/run/lock")
CLONE_NEWNS = 0x00020000
MS_BIND, MS_REC, MS_PRIVATE = 4096, 16384, 1 << 18
_LIBC: list = []


def _libc():
    """libc, loaded in the parent (before any fork: nothing to load in a child)."""
    if not _LIBC:
        try:
            import ctypes
            lib = ctypes.CDLL(None, use_errno=True)
            lib.mount.argtypes = [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_char_p, ctypes.c_ulong, ctypes.c_void_p]
            lib.unshare.argtypes = [ctypes.c_int]
            _LIBC.append(lib)
        except (OSError, AttributeError, ImportError):
            _LIBC.append(None)
    return _LIBC[0]


def prepare() -> bool:
    """Load what private_temp needs (call before forking); False where it cannot work."""
    return os.name == "posix" and os.uname().sysname == "Linux" and _libc() is not None


def private_temp(keep=()) -> bool:
    """In this process: a mount namespace of its own with empty tmpfs on /tmp, /var/tmp,
    /dev/shm and /run/lock; the folders in `keep` (the worker's own folder, the interpreter, the
    data) that lie under one of them are bound back at their paths. True when done."""
    if os.geteuid() != 0 or not prepare():
        return False
    lib = _libc()
    if lib.unshare(CLONE_NEWNS) != 0:
        return False
    if lib.mount(b"none", b"/", None, MS_REC | MS_PRIVATE, None) != 0:
        return False   # a namespace of our own, but mounts would reach the host's: mount nothing
    for top in TEMP_DIRS:
        if os.path.islink(top) or not os.path.isdir(top):
            continue
        real = os.path.realpath(top)
        inside = sorted({os.path.realpath(k) for k in keep if k}, key=len)
        inside = [k for k in inside if k == real or k.startswith(real.rstrip("/") + "/")]
        if real in inside:
            continue   # the whole folder is needed: leave it as it is
        tops = []
        for k in inside:   # the outermost ones only
            if not any(k.startswith(t + "/") for t in tops):
                tops.append(k)
        fds = []
        try:
            for k in tops:
                fds.append((k, os.open(k, os.O_PATH | os.O_DIRECTORY)))
        except OSError:
            for _, fd in fds:
                os.close(fd)
            continue
        # Bounded (a tmpfs is memory): the file-size limit alone would let many files fill it.
        ok = lib.mount(b"tmpfs", real.encode(), b"tmpfs", 0, b"mode=1777,size=512m,nr_inodes=65536") == 0
        for k, fd in fds:
            if ok:
                try:
                    here = real
                    for part in os.path.relpath(k, real).split(os.sep):
                        here = os.path.join(here, part)
                        if not os.path.isdir(here):
                            os.mkdir(here)
                            os.chmod(here, 0o711)   # passable (the umask may be 077)
                    lib.mount(f"/proc/self/fd/{fd}".encode(), k.encode(), None, MS_BIND | MS_REC, None)
                except OSError:
                    pass
            os.close(fd)
    return True
