"""The worker runtime: the only process that runs a submission's code (issue 8).

The trusted test process (tests/kit.py: kit.worker) starts `python sandbox.py` as the
unprivileged user (when it runs as root), with resource limits, in a folder of its own. The
worker imports the heavy libraries, then waits for requests on a pipe: each names a function
of a probe module (tests/problem_N/probes_*.py) and its arguments; the worker runs it and sends
back the VALUES it returned (arrays, numbers, text), never a verdict. The test decides.

Probe modules use this module:

    import sandbox
    svm_tf = sandbox.module("svm_tf")               # this worker's part: the submission's regions
                                                    # of the part, the reference's other regions
    svm_tf = sandbox.module("svm_tf", whole=True)   # the submission's file as handed in
    utils = sandbox.module("utils")                 # a given file (the kit's own, never the student's)
    sandbox.workdir(), sandbox.PART, sandbox.patch(obj, "NAME", value)

What the worker may do is narrowed by an audit hook (PEP 578), armed before any submission code
runs: no reading the grader's files (the repository's reference and tests, the grading folder),
no writing outside its own folder, no processes, signals, sockets or ctypes. Where the grader runs
as root, the user switch and file permissions are the real wall; the hook also holds where it
cannot switch users (a TA's laptop, CI without the user).

The wire format back to the trusted process is not pickle (unpickling runs code): a JSON header
and the arrays as .npy blobs, read with allow_pickle=False (encode / decode below, shared by both
sides).
"""
from __future__ import annotations

import contextlib
import importlib.util
import io
import json
import os
import random
import re
import struct
import sys
import traceback
from pathlib import Path

PART = None          # "1.ii": set when the worker is given its part
PROBLEM = None
_CONFIG: dict = {}
_MODULES: dict = {}  # (name, whole) -> module, or the text of its import error
_ACCESSED: set = set()
_PATCHES: list = []
MAX_FRAME = 1 << 28  # largest message either side accepts (256 MiB)
PRINT_LIMIT = 1 << 20

# ---- the codec (both sides) ------------------------------------------------------------------


class CodecError(TypeError):
    pass


def encode(value) -> bytes:
    """value -> bytes: a JSON tree whose arrays are stored as .npy blobs after it."""
    import numpy as np
    blobs = []

    def tree(v, depth=0):
        if depth > 64:
            raise CodecError("the value is nested more than 64 levels deep")
        if v is None or isinstance(v, (bool, str)):
            return v
        if isinstance(v, int):
            return v if abs(v) < 2 ** 63 else {"$int": str(v)}
        if isinstance(v, float):
            return {"$float": repr(v)} if v != v or v in (float("inf"), float("-inf")) else v
        if isinstance(v, bytes):
            blobs.append(np.frombuffer(v, np.uint8))
            return {"$bytes": len(blobs) - 1}
        if isinstance(v, Path):
            return {"$path": str(v)}
        if isinstance(v, (list, tuple)):
            return {"$tuple" if isinstance(v, tuple) else "$list": [tree(x, depth + 1) for x in v]}
        if isinstance(v, dict):
            if not all(isinstance(k, str) for k in v):
                raise CodecError("a returned dict must have str keys")
            return {"$dict": [[k, tree(x, depth + 1)] for k, x in v.items()]}
        if isinstance(v, np.generic):
            v = np.asarray(v)
            blobs.append(v)
            return {"$scalar": len(blobs) - 1}
        if not isinstance(v, np.ndarray) and hasattr(v, "numpy") and callable(v.numpy):
            v = v.numpy()  # a tf.Tensor / tf.Variable
            if not isinstance(v, np.ndarray):
                return tree(v, depth)
        if isinstance(v, np.ndarray):
            if v.dtype == object:
                raise CodecError("an array of Python objects cannot be returned")
            blobs.append(v)
            return {"$array": len(blobs) - 1}
        raise CodecError(f"a value of type {type(v).__name__} cannot be returned from the worker "
                         "(return numbers, strings, numpy arrays, lists or dicts)")

    header = json.dumps(tree(value)).encode()
    out = [struct.pack(">Q", len(header)), header]
    for a in blobs:
        buf = io.BytesIO()
        np.save(buf, a, allow_pickle=False)  # (np.ascontiguousarray would make 0-d arrays 1-d)
        data = buf.getvalue()
        out += [struct.pack(">Q", len(data)), data]
    return b"".join(out)


def decode(data: bytes):
    """bytes from encode() -> value (arrays read with allow_pickle=False: nothing runs)."""
    import numpy as np
    (n,), pos = struct.unpack_from(">Q", data, 0), 8
    header = json.loads(data[pos:pos + n])
    pos += n
    blobs = []
    while pos < len(data):
        (m,) = struct.unpack_from(">Q", data, pos)
        blobs.append(np.load(io.BytesIO(data[pos + 8:pos + 8 + m]), allow_pickle=False))
        pos += 8 + m

    def value(t):
        if not isinstance(t, dict):
            return t
        (tag, v), = t.items()
        if tag == "$list":
            return [value(x) for x in v]
        if tag == "$tuple":
            return tuple(value(x) for x in v)
        if tag == "$dict":
            return {k: value(x) for k, x in v}
        if tag == "$array":
            return blobs[v]
        if tag == "$scalar":
            return blobs[v][()]
        if tag == "$bytes":
            return blobs[v].tobytes()
        if tag == "$int":
            return int(v)
        if tag == "$float":
            return float(v)
        if tag == "$path":
            return Path(v)
        raise CodecError(f"unknown tag {tag!r}")

    return value(header)


def send_frame(fd: int, payload: bytes) -> None:
    data = struct.pack(">Q", len(payload)) + payload
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        view = view[n:]


def read_exact(fd: int, n: int) -> bytes:
    chunks, left = [], n
    while left:
        chunk = os.read(fd, min(left, 1 << 20))
        if not chunk:
            raise EOFError("the other side closed the pipe")
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


def read_frame(fd: int) -> bytes:
    (n,) = struct.unpack(">Q", read_exact(fd, 8))
    if n > MAX_FRAME:
        raise EOFError(f"a message of {n} bytes (more than {MAX_FRAME})")
    return read_exact(fd, n)


# ---- feedback: the student's own frames, Keras 3 hints (both sides) --------------------------

# Errors Keras 3 raises for habits students bring from Keras 2 (texts as Keras 3.16 words them),
# each with the Keras 3 way in one line. A third entry, where given, must appear in a traceback
# frame's file name (the message alone is too common).
KERAS3_HINTS = [
    (r"Argument\(s\) not recognized: \{'lr'",
     "Keras 3 way: optimizers take learning_rate=..., not lr=... (e.g. SGD(learning_rate=0.01)).", None),
    (r"object has no attribute 'output_shape'",
     "Keras 3 way: a layer has no .output_shape; use layer.output.shape (a tuple), or model.output_shape.",
     None),
    (r"'KerasTensor' object has no attribute 'get_shape'|'tuple' object has no attribute 'as_list'",
     "Keras 3 way: a tensor's .shape is a plain tuple: use x.shape (or list(x.shape)), not "
     "x.get_shape().as_list().", None),
    (r"Cannot convert '\d+' to a shape",
     "Keras 3 way: shapes are tuples: Input(shape=(2048,)), not Input(shape=2048).", None),
    (r"object is not iterable",
     "Keras 3 way: Sequential takes a list of layers: Sequential([layer]), not Sequential(layer).",
     "sequential.py"),
    (r"Layer InputLayer has no positional arguments|You cannot add a different Input layer",
     "Keras 3 way: an Input (InputLayer) may only come first in a Sequential; to stack layers on a "
     "model, put the model itself in the list or call it on a tensor (functional API).", None),
]


def hint_for(texts_and_files) -> str | None:
    """The Keras 3 hint for [(message, [frame file names]), ...] (an error and its causes)."""
    for text, files in texts_and_files:
        for pattern, hint, in_file in KERAS3_HINTS:
            if re.search(pattern, text) and (in_file is None or any(in_file in f for f in files)):
                return hint
    return None


def error_chain(exc: BaseException):
    """[(message, frame file names)] of an error and its causes / contexts."""
    out, seen = [], set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        out.append((str(exc), [f.filename for f in traceback.extract_tb(exc.__traceback__)]))
        exc = exc.__cause__ or exc.__context__
    return out


def format_frames(tb, files: dict) -> list[str]:
    """'  Problem_1/svm_tf.py, line 12, in loss' lines for the frames in the submission's files.

    files: path -> (name shown, origin) where origin[i] is the submission's line number of line
    i + 1, or the label of the reference region that line came from (None: the lines are the
    submission's own). Frames in code taken from the reference show no source."""
    out = []
    for frame in traceback.extract_tb(tb):
        info = files.get(frame.filename)
        if info is None:
            continue
        shown, origin = info
        line, lineno = frame.line, frame.lineno
        if origin is not None and lineno is not None and 0 < lineno <= len(origin):
            lineno = origin[lineno - 1]
            if isinstance(lineno, str):
                out.append(f"  {shown}, in {frame.name} (the reference's code for {lineno})\n")
                continue
        out.append(f"  {shown}, line {lineno}, in {frame.name}\n" + (f"    {line}\n" if line else ""))
    return out


# ---- the probe API (worker side) -------------------------------------------------------------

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
    whole file with whole=True) or a given file. Imported once per worker."""
    graded = _CONFIG["graded"]
    if name not in graded and name not in _CONFIG["given"]:
        raise KeyError(f"Problem {PROBLEM} has no file {name}.py")
    if name in _CONFIG["given"]:
        whole = False
    if name in graded:
        _ACCESSED.add((PROBLEM, name, None if whole else PART))
    key = (name, bool(whole))
    if key not in _MODULES:
        _MODULES[key] = _import(name, bool(whole))
    result = _MODULES[key]
    if isinstance(result, str):
        raise ImportError(result) if not result.startswith("missing:") else SubmissionMissing(result[8:])
    return result


def _file_of(name: str, whole: bool) -> dict:
    if name in _CONFIG["given"]:
        return _CONFIG["given"][name]
    return _CONFIG["graded"][name]["whole" if whole else "part"]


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
    saved = {s: sys.modules.get(s) for s in siblings}
    sys.modules.update(siblings)
    modname = f"p{PROBLEM}_{name.replace('-', '_')}_{'whole' if whole else 'part'}"
    try:
        spec = importlib.util.spec_from_file_location(modname, path)
        mod = importlib.util.module_from_spec(spec)
        if info.get("file_as"):
            mod.__file__ = info["file_as"]  # paths relative to the file land in the worker's folder
        sys.modules[modname] = mod
        spec.loader.exec_module(mod)
    except SubmissionMissing as exc:
        return str(exc)
    except BaseException as exc:  # SystemExit at import too: this module fails, the worker lives
        sys.modules.pop(modname, None)
        shown = info.get("shown", f"Problem_{PROBLEM}/{name}.py")
        if isinstance(exc, SyntaxError):
            lineno = exc.lineno
            origin = info.get("origin")
            if origin and lineno and 0 < lineno <= len(origin):
                lineno = origin[lineno - 1]
            where = f"  {shown}, line {lineno}\n    {(exc.text or '').strip()}\n"
        else:
            where = "".join(format_frames(exc.__traceback__, _student_files()))
        return f"Could not import {shown}: {type(exc).__name__}: {exc.args[0] if exc.args else exc}\n{where}"
    finally:
        for s, old in saved.items():
            if old is None:
                sys.modules.pop(s, None)
            else:
                sys.modules[s] = old
    return mod


def _student_files() -> dict:
    files = {}
    for name, variants in _CONFIG.get("graded", {}).items():
        for info in variants.values():
            if info.get("path"):
                files[info["path"]] = (info.get("shown", name), info.get("origin"))
    return files


# ---- the guard (worker side) -----------------------------------------------------------------

_WRITE_FLAGS = os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_TRUNC | os.O_APPEND
_BLOCKED = {
    "os.fork": "start processes", "os.forkpty": "start processes", "os.exec": "start programs",
    "os.posix_spawn": "start programs", "os.spawn": "start programs", "os.system": "run shell commands",
    "subprocess.Popen": "start programs", "pty.spawn": "start programs",
    "os.kill": "send signals", "os.killpg": "send signals", "signal.pthread_kill": "send signals",
    "socket.connect": "open network connections", "socket.bind": "open network connections",
    "socket.sendto": "open network connections", "socket.sendmsg": "open network connections",
    "socket.getaddrinfo": "open network connections", "socket.gethostbyname": "open network connections",
    "ctypes.dlopen": "load C libraries", "ctypes.dlsym": "load C libraries",
    "ctypes.dlsym/handle": "load C libraries", "ctypes.call_function": "call C functions",
    "ctypes.cdata": "read raw memory", "ctypes.addressof": "read raw memory",
    "ctypes.string_at": "read raw memory", "ctypes.PyObj_FromPtr": "read raw memory",
    "gc.get_objects": "walk the interpreter's objects", "gc.get_referrers": "walk the interpreter's objects",
    "gc.get_referents": "walk the interpreter's objects", "sys.setprofile": "trace the worker",
    "sys.settrace": "trace the worker", "sys._current_frames": "read other threads' frames",
    "os.setuid": "change user", "os.setgid": "change user", "os.setresuid": "change user",
    "resource.setrlimit": "change the resource limits", "resource.prlimit": "change the resource limits",
    "os.chroot": "change the root folder", "sqlite3.connect": "open databases",
    "webbrowser.open": "open a browser", "ftplib.connect": "open network connections",
    "urllib.Request": "open network connections", "http.client.connect": "open network connections",
}
_PATH_WRITES = {"os.remove", "os.rename", "os.rmdir", "os.mkdir", "os.chmod", "os.chown",
                "os.link", "os.symlink", "os.truncate", "os.utime", "os.chflags", "os.lchflags",
                "os.mkfifo", "os.mknod", "shutil.rmtree", "shutil.move", "os.setxattr",
                "os.removexattr"}
_PATH_READS = {"os.listdir", "os.scandir", "os.chdir", "glob.glob", "os.walk", "os.fwalk",
               "os.getxattr", "os.listxattr"}
_PATH_COPIES = {"shutil.copyfile", "shutil.copytree", "shutil.copymode", "shutil.copystat"}  # (src, dst)


def _under(path: str, roots) -> str | None:
    for root in roots:
        if path == root or path.startswith(root.rstrip("/") + "/"):
            return root
    return None


def _make_guard(deny_read, allow_read, allow_write, what="the code under test"):
    """An audit hook enforcing the policy; everything it needs lives in its closure."""
    deny_read = tuple(os.path.realpath(p) for p in deny_read)
    allow_read = tuple(os.path.realpath(p) for p in allow_read)
    allow_write = tuple(os.path.realpath(p) for p in allow_write) + ("/dev/null",)
    blocked = dict(_BLOCKED)
    path_writes, path_reads, copies = frozenset(_PATH_WRITES), frozenset(_PATH_READS), frozenset(_PATH_COPIES)
    realpath, fspath = os.path.realpath, os.fspath

    def readable(p):
        deny = _under(p, deny_read)
        if deny is None:
            return True
        allow = _under(p, allow_read + allow_write)  # the more specific rule wins
        return allow is not None and len(allow) >= len(deny)

    def norm(p):
        if isinstance(p, int) or p is None:
            return None
        try:
            p = fspath(p)
            if isinstance(p, bytes):
                p = p.decode("utf-8", "surrogateescape")
            return realpath(p)
        except (TypeError, ValueError):
            return None

    cut = frozenset(_CUT_MODULES)

    def guard(event, args):
        if event in blocked:
            raise PermissionError(f"{what} may not {blocked[event]} ({event})")
        if event == "import" and args and args[0] in cut:
            raise PermissionError(f"{what} may not start processes (import {args[0]})")
        if event == "open":
            path = norm(args[0])
            if path is None:
                return
            mode, flags = args[1], args[2] if len(args) > 2 else 0
            writing = (isinstance(mode, str) and any(c in mode for c in "wax+")) or \
                (isinstance(flags, int) and flags & _WRITE_FLAGS)
            if writing and _under(path, allow_write) is None:
                raise PermissionError(f"{what} may write only in its own folder, not {args[0]!r}")
            if not readable(path):
                raise PermissionError(f"{what} may not read {args[0]!r}: a check's code reads only its "
                                      "inputs, its own folder and the installed packages, not the kit's files")
        elif event in path_writes or event in path_reads or event in copies:
            for i, a in enumerate(args[:2]):
                path = norm(a) if isinstance(a, (str, bytes, os.PathLike)) else None
                if path is None:
                    continue
                write = event in path_writes or (event in copies and i == 1)
                if write and _under(path, allow_write) is None:
                    raise PermissionError(f"{what} may change files only in its own folder ({event} {a!r})")
                if not readable(path):
                    raise PermissionError(f"{what} may not read {a!r} ({event}): a check's code reads only "
                                          "its inputs, its own folder and the installed packages")

    return guard


# C modules that start processes below the audit events (subprocess.Popen raises its event in
# Python, then calls _posixsubprocess.fork_exec): taken out of reach before the guard is armed.
_CUT_MODULES = ("_posixsubprocess",)


def arm(deny_read, allow_read, allow_write, what="the code under test") -> None:
    """Install the guard for the rest of this process (an audit hook cannot be removed)."""
    for name in _CUT_MODULES:
        sys.modules.pop(name, None)
        for mod in list(sys.modules.values()):
            if getattr(mod, name, None) is not None:
                try:
                    setattr(mod, name, None)
                except (AttributeError, TypeError):
                    pass
    sys.addaudithook(_make_guard(deny_read, allow_read, allow_write, what))


# ---- the worker process ----------------------------------------------------------------------

PRELOAD = {0: ("ctypes", "numpy", "tensorflow", "keras"),
           -1: ("numpy", "tensorflow", "keras", "matplotlib.pyplot", "sklearn.svm", "skimage.feature",
                "PIL.Image", "gymnasium"),  # the zygote: every problem's
           1: ("numpy", "tensorflow", "keras", "matplotlib.pyplot", "sklearn.svm", "skimage.feature"),
           2: ("numpy", "tensorflow", "keras", "matplotlib.pyplot", "PIL.Image"),
           3: ("numpy", "tensorflow", "keras", "gymnasium", "matplotlib.pyplot")}


def _preload(problem: int) -> None:
    """Import the heavy libraries before any submission code (TensorFlow's start-up noise hidden)."""
    import importlib
    import warnings
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    saved = os.dup(2)
    null = os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 2)
    try:
        for name in ("ctypes",) + PRELOAD.get(problem, PRELOAD[0]):
            try:
                importlib.import_module(name)
            except Exception:
                pass
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(null)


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


_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_KERAS_WRAP = re.compile(r"^Exception encountered when calling (?P<where>[\w.]+)\(\)\.\s*\n\s*\n(?P<inner>.*?)"
                         r"(\n\s*\nArguments received by .*)?$", re.S)


def clean_message(text: str) -> str:
    """An error's message as a student should read it: no terminal colour codes, and Keras 3's
    "Exception encountered when calling SVM.call()" wrapper reduced to the error inside it."""
    text = _ANSI.sub("", text)
    m = _KERAS_WRAP.match(text.strip())
    if m and m.group("inner").strip():
        inner = m.group("inner").strip()
        if re.fullmatch(r"Problem \d \([ivxlc]+\): [^\n]*", inner):  # a stub's own line
            return inner
        return f"{inner} (in {m.group('where')}())"
    return text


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
    frames = format_frames(exc.__traceback__, _student_files())
    chain = error_chain(exc)
    text = _scrub_paths(clean_message(str(exc)))
    if isinstance(exc, KeyError) and exc.args:
        text = repr(exc.args[0])
    return {"type": type(exc).__name__, "module": type(exc).__module__, "message": text[:20000],
            "frames": frames[-30:], "hint": hint_for(chain),
            "import_error": isinstance(exc, (ImportError, SubmissionMissing)) and text.startswith(("Could not import", "Problem_"))}


def handle(request: dict) -> bytes:
    """Run one call request; the answer frame's bytes (meta, then the value or the error)."""
    out = _CappedText()
    _ACCESSED.clear()
    _reseed()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
            probe = importlib.import_module(request["module"])
            fn = getattr(probe, request["function"])
            value = fn(*request.get("args", ()), **request.get("kwargs", {}))
        try:
            payload = encode({"ok": True, "value": value})
        except CodecError as exc:
            payload = encode({"ok": False, "codec": str(exc)})
    except BaseException as exc:  # SystemExit and KeyboardInterrupt from the code: report them
        payload = encode({"ok": False, "error": _error_record(exc)})
    finally:
        _undo_patches()
    meta = encode({"printed": out.text(), "accessed": sorted(map(list, _ACCESSED), key=str)})
    return struct.pack(">Q", len(meta)) + meta + payload


def _serve(rfd: int, wfd: int) -> None:
    import pickle
    while True:
        try:
            request = pickle.loads(read_frame(rfd))  # from the trusted side: it may send pickles
        except EOFError:
            return
        if request.get("op") == "stop":
            return
        send_frame(wfd, handle(request))


@contextlib.contextmanager
def in_process(config: dict, modules: dict):
    """Serve calls inside this process with `config` (the "inprocess" mode of tests/workers.py,
    for machines that cannot start workers: no isolation)."""
    global _CONFIG, PART, PROBLEM, _MODULES
    saved = (_CONFIG, PART, PROBLEM, _MODULES)
    _CONFIG, PART, PROBLEM, _MODULES = config, config["part"], config["problem"], modules
    try:
        yield
    finally:
        _CONFIG, PART, PROBLEM, _MODULES = saved


def zygote_main(ctl_fd: int) -> None:
    """`python sandbox.py --zygote FD`: import the libraries once, then fork one worker per
    request (a fork after importing TensorFlow, before any op runs, is safe and saves its
    3-10 s start-up per part). Requests come on a Unix socket with the worker's two pipe ends
    attached; the answer is the worker's pid. The zygote runs no submission code."""
    import socket
    sys.modules["sandbox"] = sys.modules[__name__]
    os.umask(0o077)
    _preload(-1)
    ctl = socket.socket(fileno=ctl_fd)
    ctl.sendall(b"ready\n")
    statuses: dict[int, int] = {}
    while True:
        try:
            msg, fds, _, _ = socket.recv_fds(ctl, 65536, 2)
        except OSError:
            return
        if not msg:
            return
        request = json.loads(msg)
        while True:  # reap the workers that ended, keeping their exit status for the trusted side
            try:
                pid, status = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                break
            if pid == 0:
                break
            statuses[pid] = status
        if request["op"] == "status":
            pid, status, waited = request["pid"], None, 0.0
            while pid not in statuses and waited < 5:
                try:
                    got, st = os.waitpid(pid, os.WNOHANG)
                except ChildProcessError:
                    break
                if got:
                    statuses[got] = st
                    break
                import time
                time.sleep(0.05)
                waited += 0.05
            status = statuses.pop(pid, None)
            code = None if status is None else (os.waitstatus_to_exitcode(status))
            ctl.sendall(json.dumps({"code": code}).encode() + b"\n")
            continue
        pid = os.fork()
        if pid == 0:
            ctl.close()
            os.setsid()  # a session of its own: killpg stops it and all it may start
            os.environ.update(request["env"])
            import tempfile
            tempfile.tempdir = None  # the zygote's was cached at import: take this TMPDIR
            os.chdir(request["home"])
            import resource
            cpu = int(request.get("cpu_s", 0))
            if cpu:
                resource.setrlimit(resource.RLIMIT_CPU, (cpu, cpu))
            _worker(fds[0], fds[1])
            os._exit(0)
        for fd in fds:
            os.close(fd)
        ctl.sendall(json.dumps({"pid": pid}).encode() + b"\n")


def _worker(rfd: int, wfd: int) -> None:
    global PART, PROBLEM, _CONFIG
    import pickle
    send_frame(wfd, b"ready")
    try:
        config = pickle.loads(read_frame(rfd))
    except EOFError:
        return
    _CONFIG, PART, PROBLEM = config, config["part"], config["problem"]
    sys.path[:0] = [config["support"]]
    os.chdir(config["home"])
    arm(config["deny_read"], config["allow_read"], config["allow_write"])
    _serve(rfd, wfd)
    sys.stdout.flush()
    os._exit(0)  # skip interpreter teardown (TensorFlow's can take seconds)


def main() -> None:
    """`python sandbox.py RFD WFD PROBLEM`: one worker in a fresh interpreter (the "spawn" mode)."""
    sys.modules["sandbox"] = sys.modules[__name__]  # probes `import sandbox`: this very module
    rfd, wfd, problem = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
    os.umask(0o077)
    _preload(problem)
    _worker(rfd, wfd)


def run_script_main(argv: list[str]) -> None:
    """`python sandbox.py --script POLICY.json SCRIPT ARGS...`: run a student's script as
    `python SCRIPT ARGS` would, with the guard armed (end-to-end checks)."""
    import runpy
    policy = json.loads(Path(argv[0]).read_text())
    script, args = argv[1], argv[2:]
    problem_dir = str(Path(script).resolve().parent)
    sys.path.insert(0, problem_dir)  # as `python SCRIPT` puts the script's folder first
    sys.argv = [script, *args]
    _preload(int(policy.get("problem", 0)))  # TensorFlow loads its C libraries before the guard
    arm(policy["deny_read"], policy["allow_read"] + [problem_dir], policy["allow_write"],
        what="the script under test")
    runpy.run_path(script, run_name="__main__")


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--script":
        run_script_main(sys.argv[2:])
    elif len(sys.argv) > 1 and sys.argv[1] == "--zygote":
        zygote_main(int(sys.argv[2]))
    else:
        main()
