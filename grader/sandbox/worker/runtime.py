"""Inside a worker: the only process that runs a submission's code.

The trusted side (grader/sandbox/client.py) starts this runtime as the unprivileged user (when
it runs as root), with resource limits, in a folder of its own. The worker imports the heavy
libraries, then waits for requests on a pipe: each names a function of a probe module
(tests/problem_N/probes_*.py) and its arguments; the worker runs it and sends back the VALUES it
returned (arrays, numbers, text), never a verdict. The test decides.

Probe modules use this module, as `import kit` (the shipped probes) or
`from grader.sandbox.worker import runtime` (the grading probes):

    svm_tf = kit.module("svm_tf")               # this worker's part: the submission's regions
                                                # of the part, the reference's other regions
    svm_tf = kit.module("svm_tf", whole=True)   # the submission's file as handed in
    utils = kit.module("utils")                 # a given file (the kit's own, never the student's)
    kit.workdir(), kit.PART, kit.patch(obj, "NAME", value)

The guard (guard.py) is armed before any submission code runs.
"""
from __future__ import annotations

import contextlib
import importlib.util
import io
import os
import random
import struct
import sys
import types
from pathlib import Path

import kitcore  # tests/kitcore.py's copy (grader/__init__ puts its folder on the path)

from grader.sandbox.worker import codec, guard, messages


PART = None          # "1.ii": set when the worker is given its part


PROBLEM = None


_CONFIG: dict = {}


_MODULES: dict = {}  # (name, whole) -> module, or the text of its import error


_ACCESSED: set = set()


_PATCHES: list = []


PRINT_LIMIT = 1 << 20


def workdir() -> Path:
    """The worker's own writable folder (its cwd, HOME and TMPDIR)."""
    return Path(_CONFIG["home"])


def patch(obj, name: str, value) -> None:
    """Set obj.name = value until the current call ends (like pytest's monkeypatch.setattr)."""
    missing = object()
    _PATCHES.append((obj, name, getattr(obj, name, missing), missing))
    setattr(obj, name, value)


def _undo_patches() -> None:
    while _PATCHES:
        obj, name, old, missing = _PATCHES.pop()
        try:
            if old is missing:
                delattr(obj, name)
            else:
                setattr(obj, name, old)
        except Exception:
            pass


class SubmissionMissing(FileNotFoundError):
    pass


def module(name: str, whole: bool = False):
    """A module of this worker's problem: a graded file (this part's splice, or the submission's
    whole file with whole=True), a module of the student's own beside it, or a given file.
    Imported once per worker."""
    graded = _CONFIG["graded"]
    if name not in graded and name not in _CONFIG["given"] and name not in _CONFIG.get("helpers", {}):
        raise KeyError(f"Problem {PROBLEM} has no file {name}.py")
    if name in _CONFIG["given"]:
        whole = False
    if name in graded:
        _ACCESSED.add((PROBLEM, name, None if whole else PART))
    key = (name, bool(whole))
    if key not in _MODULES:
        # A file that imports itself back through its siblings gets this, not endless recursion.
        _MODULES[key] = f"Problem_{PROBLEM}/{name}.py is imported again while it is being imported (a circular import)"
        _MODULES[key] = _import(name, bool(whole))
    result = _MODULES[key]
    if isinstance(result, str):
        raise ImportError(result) if not result.startswith("missing:") else SubmissionMissing(result[8:])
    return result


def _file_of(name: str, whole: bool) -> dict:
    if name in _CONFIG["given"]:
        return _CONFIG["given"][name]
    own = _CONFIG["graded"] if name in _CONFIG["graded"] else _CONFIG["helpers"]
    return own[name]["whole" if whole else "part"]


def _import(name: str, whole: bool):
    info = _file_of(name, whole)
    if info.get("missing"):
        return "missing:" + info["missing"]
    path = info["path"]
    # The file's own sibling imports (`from utils import ...`, `import retrain`) get this
    # problem's modules: given ones, graded ones in the same variant (whole or this part's).
    siblings = {}
    for sib in info.get("imports", ()):
        if sib == name:
            continue
        try:
            siblings[sib] = module(sib, whole)
        except (ImportError, FileNotFoundError) as exc:
            return str(exc)
    modname = f"p{PROBLEM}_{name.replace('-', '_')}_{'whole' if whole else 'part'}"
    try:
        return kitcore.exec_file(modname, path, siblings, file_as=info.get("file_as"))
    except SubmissionMissing as exc:
        return str(exc)
    except BaseException as exc:  # SystemExit at import too: this module fails, the worker lives
        shown = info.get("shown", f"Problem_{PROBLEM}/{name}.py")
        if isinstance(exc, SyntaxError):
            lineno = exc.lineno
            origin = info.get("origin")
            if origin and lineno and 0 < lineno <= len(origin):
                lineno = origin[lineno - 1]
            where = f"  {shown}, line {lineno}\n    {(exc.text or '').strip()}\n"
        else:
            where = "".join(messages.format_frames(exc.__traceback__, _student_files()))
        what = messages.missing_module(exc, PROBLEM) or f"{type(exc).__name__}: {exc.args[0] if exc.args else exc}"
        return f"Could not import {shown}: {what}\n{where}"


def _student_files() -> dict:
    files = {}
    for name, variants in [*_CONFIG.get("graded", {}).items(), *_CONFIG.get("helpers", {}).items()]:
        for info in variants.values():
            if info.get("path"):
                files[info["path"]] = (info.get("shown", name), info.get("origin"))
    return files


class _LaterImports:
    """`from critic_net import make_critic` inside a function runs at call time, after the file's
    import put its siblings back: this finder gives this problem's modules then too (the part's
    variant: the worker's own), as Python would find them beside the file."""

    def find_spec(self, fullname, path=None, target=None):
        names = (_CONFIG.get("graded", {}), _CONFIG.get("helpers", {}), _CONFIG.get("given", {}))
        if path is not None or not any(fullname in n for n in names):
            return None
        return importlib.util.spec_from_loader(fullname, self)

    def create_module(self, spec):
        return module(spec.name)

    def exec_module(self, mod):
        pass


class _CappedText(io.TextIOBase):
    """Collects what the code prints during a call, up to PRINT_LIMIT characters."""

    def __init__(self):
        self.parts, self.size, self.dropped = [], 0, 0

    def writable(self):
        return True

    def write(self, s):
        s = str(s)
        room = PRINT_LIMIT - self.size
        if room > 0:
            self.parts.append(s[:room])
            self.size += min(len(s), room)
        self.dropped += max(0, len(s) - max(room, 0))
        return len(s)

    def text(self):
        more = f"\n[... {self.dropped} more characters left out ...]" if self.dropped else ""
        return "".join(self.parts) + more


def _reseed() -> None:
    random.seed(0)
    if "numpy" in sys.modules:
        sys.modules["numpy"].random.seed(0)
    if "keras" in sys.modules:
        try:
            sys.modules["keras"].utils.set_random_seed(0)
        except Exception:
            pass


def _scrub_paths(text: str) -> str:
    """The worker's own paths in a message (TensorFlow's "in user code" reports name files) as
    the student knows them: Problem_3/A2C.py, not /tmp/kit-sandbox-.../code/Problem_3/part/A2C.py."""
    for path, (shown, _) in sorted(_student_files().items(), key=lambda kv: -len(kv[0])):
        text = text.replace(path, shown)
    for variants in (_CONFIG.get("given") or {}).values():
        if variants.get("path"):
            text = text.replace(variants["path"], f"Problem_{PROBLEM}/{Path(variants['path']).name}")
    for root, name in ((_CONFIG.get("home"), "<your folder>"), (str(Path(_CONFIG.get("home", "/nonexistent")).parent / "code"), "<kit>")):
        if root:
            text = text.replace(root, name)
    return text


def _error_record(exc: BaseException) -> dict:
    frames = messages.format_frames(exc.__traceback__, _student_files())
    chain = messages.error_chain(exc)
    text = _scrub_paths(messages.missing_module(exc, PROBLEM) or messages.clean_message(str(exc)))
    if isinstance(exc, KeyError) and exc.args:
        text = repr(exc.args[0])
    return {"type": type(exc).__name__, "module": type(exc).__module__, "message": text[:20000],
            "frames": frames[-30:], "hint": messages.hint_for(chain),
            "import_error": isinstance(exc, (ImportError, SubmissionMissing)) and text.startswith(("Could not import", "Problem_"))}


def _functions(namespace: dict, modname: str) -> list:
    return [f for f in namespace.values()
            if isinstance(f, types.FunctionType) and f.__module__ == modname]


def seal(support: str) -> tuple:
    """Import every probe module of this worker; return the probe table ((module, function) ->
    the function) and the operations that put back, before and after each call, what the
    submission's code may have rebound since: a probe, its module's globals (`kit`, `np`), a
    function's code or defaults, the runtime's and numpy's own names. Only _serve holds them
    (read-only, builtins only: nothing the code can rebind), so a request reaches the grader's
    probe and the values that come back are the submission's code's own, called the grader's
    way. The tests do not rest on this: every expected value is computed on the trusted side,
    from inputs the worker cannot predict."""
    root = Path(support)
    names = [p.stem for p in root.glob("*.py")] + \
        [f"{d.name}.{p.stem}" for d in root.iterdir() if d.is_dir() for p in d.glob("*.py")]
    probes, kept = {}, {}
    for name in sorted(names):
        try:
            mod = importlib.import_module(name)
        except Exception:  # a probe module that cannot import here is not callable here
            continue
        kept[mod.__name__] = mod
        for fn in _functions(vars(mod), mod.__name__):
            # Each probe is the support folder's own code, not a stand-in planted before the seal.
            if Path(fn.__code__.co_filename).resolve().is_relative_to(root.resolve()):
                probes[(mod.__name__, fn.__name__)] = fn
    for name in (__name__, codec.__name__, kitcore.__name__, messages.__name__, "numpy"):
        if name in sys.modules:
            kept[name] = sys.modules[name]
    ops = []
    for mod in kept.values():
        ns = vars(mod)
        ops.append((ns.update, (types.MappingProxyType(dict(ns)),)))
        for f in _functions(ns, mod.__name__):
            ops += [(setattr, (f, "__code__", f.__code__)), (setattr, (f, "__defaults__", f.__defaults__))]
    return types.MappingProxyType(probes), tuple(ops)


def _call(fn, request: dict, restore=()) -> bytes:
    """Run one probe call; the answer frame's bytes: meta (what the call used), the printed
    text (UTF-8), then the value or the error (codec), each after its 8-byte length."""
    out = _CappedText()
    _ACCESSED.clear()
    _reseed()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
            if fn is None:
                raise LookupError(f"no probe {request.get('module')}.{request.get('function')} in this worker")
            value = fn(*request.get("args", ()), **request.get("kwargs", {}))
        for op, args in restore:  # what the code rebound while it ran does not encode the answer
            op(*args)
        try:
            payload = codec.encode({"ok": True, "value": value})
        except codec.CodecError as exc:
            payload = codec.encode({"ok": False, "codec": str(exc)})
    except BaseException as exc:  # SystemExit and KeyboardInterrupt from the code: report them
        payload = codec.encode({"ok": False, "error": _error_record(exc)})
    finally:
        _undo_patches()
    meta = codec.encode({"accessed": sorted(map(list, _ACCESSED), key=str)})
    printed = out.text().encode("utf-8", "replace")
    return struct.pack(">Q", len(meta)) + meta + struct.pack(">Q", len(printed)) + printed + payload


def handle(request: dict) -> bytes:
    """One call request in the "inprocess" mode (no worker, no table): the probe by name."""
    return _call(getattr(importlib.import_module(request["module"]), request["function"]), request)


def _serve(rfd: int, wfd: int, probes, restore) -> None:
    import pickle
    loads = pickle.loads
    while True:
        for op, args in restore:  # this frame's code cannot be rebound: the table holds here
            op(*args)
        try:
            request = loads(codec.read_frame(rfd))  # from the trusted side: it may send pickles
        except EOFError:
            return
        if request.get("op") == "stop":
            return
        fn = probes.get((request.get("module"), request.get("function")))
        codec.send_frame(wfd, _call(fn, request, restore))


@contextlib.contextmanager
def in_process(config: dict, cache: dict):
    """Serve calls inside this process with `config` (the "inprocess" mode of client.py,
    for machines that cannot start workers: no isolation)."""
    global _CONFIG, PART, PROBLEM, _MODULES
    saved = (_CONFIG, PART, PROBLEM, _MODULES)
    _CONFIG, PART, PROBLEM, _MODULES = config, config["part"], config["problem"], cache
    try:
        yield
    finally:
        _CONFIG, PART, PROBLEM, _MODULES = saved


def serve(rfd: int, wfd: int) -> None:
    """A worker's life: its part's configuration from the trusted side, the guard armed, the probe
    table sealed, then requests served until the pipe closes."""
    global PART, PROBLEM, _CONFIG
    import pickle
    codec.send_frame(wfd, b"ready")
    try:
        config = pickle.loads(codec.read_frame(rfd))
    except EOFError:
        return
    _CONFIG, PART, PROBLEM = config, config["part"], config["problem"]
    sys.modules["kit"] = sys.modules[__name__]  # the probes' `import kit` (the students' is tests/kit.py)
    sys.path[:0] = [config["support"]]
    os.chdir(config["home"])
    guard.arm(config["deny_read"], config["allow_read"], config["allow_write"])
    # The probe table is built and sealed while nothing that can reach a submission's file is on
    # the import path; only then may the submission's modules be found.
    probes, restore = seal(config["support"])
    sys.meta_path.insert(0, _LaterImports())
    _serve(rfd, wfd, probes, restore)
    sys.stdout.flush()
    os._exit(0)  # skip interpreter teardown (TensorFlow's can take seconds)
