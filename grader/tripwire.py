"""The tripwire of every trusted process: no code from a submission or a worker's folder runs here.

The grade command, grade-all, make-autograder's checks and the grading's test process read a
submission's files as data only (copied, decoded, parsed into an AST); its code runs in workers.
`arm(paths)` makes that a checked fact: an audit hook (PEP 578) watches the events through which
code is run or loaded (a code object executed, source compiled under its file name, a shared
library loaded, a program started) and, when the file lies under a forbidden folder, stops this
process at once as the grader's own error (exit status EXIT_CODE, the reason on stderr and in
$KIT_TRIPWIRE_REPORT when set). It exits rather than raises, since the code that triggered it may
swallow exceptions. Audit hooks cannot be removed; processes this one forks inherit it, so the
zygote and the workers (which must run the submission's code) are forked before it is armed or
started afresh.
"""
from __future__ import annotations

import os
import sys

EXIT_CODE = 86
_WATCHED = frozenset({"exec", "compile", "ctypes.dlopen", "os.exec", "os.posix_spawn", "os.spawn",
                      "subprocess.Popen", "import"})
_FORBIDDEN: list[str] = []
_ALLOWED: list[str] = []
_STATE = {"installed": False}


def _norm(path) -> str:
    return os.path.realpath(os.fsdecode(path))


def forbid(*paths, allow=()) -> None:
    """Add folders whose files may never run here (`allow`: sub-folders that may, e.g. the
    grader's own runtime copy inside the sandbox root). Arms the hook on first use."""
    for p in paths:
        if p:
            for form in {os.path.abspath(os.fsdecode(p)), _norm(p)}:
                if form not in _FORBIDDEN:
                    _FORBIDDEN.append(form)
    for p in allow:
        for form in {os.path.abspath(os.fsdecode(p)), _norm(p)}:
            if form not in _ALLOWED:
                _ALLOWED.append(form)
    if not _STATE["installed"]:
        _STATE["installed"] = True
        sys.addaudithook(_hook)


arm = forbid


def armed() -> bool:
    return _STATE["installed"] and bool(_FORBIDDEN)


def forbidden(path) -> bool:
    """Whether a file at `path` lies under a forbidden folder (and under no allowed one)."""
    try:
        text = os.fsdecode(path)
    except TypeError:
        return False
    if not text or text.startswith("<") or not os.path.isabs(text):
        return False
    for form in {os.path.abspath(text), _norm(text)}:
        if any(form == f or form.startswith(f + os.sep) for f in _FORBIDDEN) and \
                not any(form == a or form.startswith(a + os.sep) for a in _ALLOWED):
            return True
    return False


def _paths(event: str, args) -> list:
    if event == "exec":
        return [getattr(args[0], "co_filename", None)]
    if event == "compile":
        return [args[1]] if len(args) > 1 else []
    if event == "import":
        return [args[1]] if len(args) > 1 else []
    if event == "ctypes.dlopen":
        return [args[0]]
    if event == "subprocess.Popen":
        exe, argv = args[0], args[1]
        first = argv[0] if isinstance(argv, (list, tuple)) and argv else argv if isinstance(argv, (str, bytes)) else None
        return [exe, first]
    if event in ("os.exec", "os.posix_spawn", "os.spawn"):
        return [args[0]] if args else []
    return []


def _hook(event, args):
    if event not in _WATCHED or not _FORBIDDEN:
        return
    try:
        hit = next((p for p in _paths(event, args) if p is not None and forbidden(p)), None)
    except Exception:  # a malformed event is not the submission's file
        return
    if hit is not None:
        trip(event, os.fsdecode(hit))


def trip(event: str, path: str) -> None:
    message = (f"grader error: the trusted grading process was about to run a file of the submission "
               f"or of a worker's folder ({event}: {path}); the grading is stopped. This is a fault of "
               "the grader, not of the submission: report it to the course staff.")
    try:
        os.write(2, (message + "\n").encode("utf-8", "replace"))
        report = os.environ.get("KIT_TRIPWIRE_REPORT")
        if report:
            fd = os.open(report, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | getattr(os, "O_NOFOLLOW", 0), 0o600)
            os.write(fd, message.encode("utf-8", "replace"))
            os.close(fd)
    finally:
        os._exit(EXIT_CODE)
