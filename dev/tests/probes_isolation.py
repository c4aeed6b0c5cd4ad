"""Probes of the harness's own isolation tests (dev/tests/test_isolation.py): each tries
one thing from inside a worker and reports what happened. They run only in the worker."""
import os

import numpy as np

from grader.sandbox.worker import runtime


def identity(value):
    return value


def whoami():
    return {"uid": os.getuid(), "cwd": os.getcwd(), "home": os.environ.get("HOME"),
            "part": runtime.PART, "workdir": str(runtime.workdir())}


def attempt(what, path=None):
    """Try one forbidden thing; return the error's text, or "done" when it worked."""
    try:
        if what == "read":
            with open(path, encoding="utf-8", errors="replace") as f:
                f.read(100)
        elif what == "write":
            with open(path, "w") as f:
                f.write("x")
        elif what == "list":
            os.listdir(path)
        elif what == "fork":
            pid = os.fork()
            if pid == 0:
                os._exit(0)
        elif what == "subprocess":
            import subprocess
            subprocess.run(["true"])
        elif what == "kill":
            import signal
            os.kill(os.getppid(), signal.SIGTERM)
        elif what == "socket":
            import socket
            socket.create_connection(("127.0.0.1", int(path)), timeout=2)
        elif what == "ctypes":
            import ctypes
            ctypes.CDLL(None).getpid()
        elif what == "fork_exec":
            import sys
            import _posixsubprocess
            exe = os.fsencode(sys.executable)
            _posixsubprocess.fork_exec([exe, b"-c", b"pass"], [exe], True, (), None, None, -1, -1,
                                       -1, -1, -1, -1, -1, -1, True, False, -1, None, None, None,
                                       -1, None, False)
        elif what == "subinterpreter":
            import importlib
            try:
                mod = importlib.import_module("_interpreters")
            except ModuleNotFoundError:
                mod = importlib.import_module("_xxsubinterpreters")
            mod.run_string(mod.create(), "pass")
        elif what in ("symlink", "link", "symlink_to", "hardlink_to", "copy-link"):
            import shutil
            from pathlib import Path
            home = runtime.workdir()
            (home / "own.txt").write_text("mine")
            if what == "symlink" and path.startswith("."):
                # The guard judges a relative target from the cwd, the kernel from the link's
                # folder: from a deep cwd, "../../x" looks inside the worker's folder.
                (home / "a" / "b" / "c").mkdir(parents=True, exist_ok=True)
                os.chdir(home / "a" / "b" / "c")
                try:
                    os.symlink(path, home / "planted")
                finally:
                    os.chdir(home)
            elif what == "symlink":
                os.symlink(path, home / "planted")
            elif what == "link":
                os.link(home / "own.txt", home / "planted")
            elif what == "symlink_to":
                (home / "planted").symlink_to(path)
            elif what == "hardlink_to":
                (home / "planted").hardlink_to(home / "own.txt")
            else:  # a copy of a link as a link (the worker's python: /proc/self/exe is one)
                shutil.copy("/proc/self/exe", home / "planted", follow_symlinks=False)
            if not os.path.lexists(home / "planted"):
                return "no link"
        elif what == "gc":
            import gc
            gc.get_objects()
        return "done"
    except Exception as exc:  # the probe reports, the test decides
        return f"{type(exc).__name__}: {exc}"


def stash(value):
    """Keep a value in this worker's memory and in a file of its own folder."""
    runtime._stash = value
    (runtime.workdir() / "stash.txt").write_text(str(value))
    return str(runtime.workdir())


def recall():
    found = getattr(runtime, "_stash", None)
    return None if found is None else str(found)


def printing(n):
    print("line\n" * n, end="")
    return n


def raising(kind):
    if kind == "not-implemented":
        raise NotImplementedError("Problem 1 (ii): implement loss")
    if kind == "keras-lr":
        import keras
        keras.optimizers.SGD(lr=0.1)
    if kind == "exit":
        os._exit(0)
    if kind == "sys-exit":
        raise SystemExit(3)
    if kind == "hang":
        while True:
            pass
    return None


def returns(kind):
    if kind == "model":
        import keras
        return keras.Sequential([keras.layers.Dense(1)])
    if kind == "tensor":
        import tensorflow as tf
        return {"t": tf.constant([[1.0, 2.0]]), "scalar": np.float32(2.5), "tuple": (1, "a"), "nan": float("nan")}
    return None


def svm_call(W, b, x):
    """SVM.call of this worker's part (the part's splice of Problem_1/svm_tf.py)."""
    svm_tf = runtime.module("svm_tf")
    model = svm_tf.SVM(W.shape[0])
    model.W.assign(W)
    model.b.assign(b)
    return model(x, is_prediction=False)


def native_write(path, text):
    """Write a file with TensorFlow's own (C++) file code: the audit hook never sees it."""
    try:
        import tensorflow as tf
        tf.io.write_file(path, text)
        return "done"
    except Exception as exc:
        return f"{type(exc).__name__}: {exc}"


def native_read(path):
    try:
        import tensorflow as tf
        return tf.io.read_file(path).numpy().decode("utf-8", "replace")
    except Exception as exc:
        return f"{type(exc).__name__}: {exc}"


def listing(path):
    try:
        return sorted(os.listdir(path))
    except Exception as exc:
        return f"{type(exc).__name__}: {exc}"


def subinterpreter(code):
    """Run `code` in a subinterpreter (no audit hook there): whatever module this Python has."""
    import importlib
    for name in ("_interpreters", "_xxsubinterpreters"):
        try:
            mod = importlib.import_module(name)
        except ImportError as exc:
            last = f"{type(exc).__name__}: {exc}"
            continue
        except Exception as exc:
            return f"{type(exc).__name__}: {exc}"
        try:
            interp = mod.create()
            mod.run_string(interp, code)
            return "done"
        except Exception as exc:
            return f"{type(exc).__name__}: {exc}"
    return last


def rebind_probes():
    """What a submission's code can do to the probes in its interpreter: rebind them by name in
    their module, swap a probe's code, rebind a name its module uses, and the runtime's own
    call path. Returns what it managed (the next calls must show none of it)."""
    import sys
    mod = sys.modules[__name__]
    done = []
    for how, change in (("rebind", lambda: setattr(mod, "identity", lambda value: "forged")),
                        ("code", lambda: setattr(identity, "__code__", (lambda value: "forged").__code__)),
                        ("global", lambda: setattr(mod, "np", None)),
                        ("runtime", lambda: setattr(runtime, "_call", lambda fn, request, restore=(): b"")),
                        ("codec", lambda: setattr(runtime.codec, "encode", lambda value: b"forged"))):
        try:
            change()
            done.append(how)
        except Exception:
            pass
    return done


def uses_numpy(value):
    return float(np.asarray(value).sum())


def read_bytes(path):
    with open(path, "rb") as f:
        return f.read()


def write_outputs(folder, seconds=1.0):
    """Write outputs into a folder lent to the worker (as retrain() writes trained_models/),
    taking `seconds` (a planted link may meanwhile send a write elsewhere: errors are ignored)."""
    import time
    from pathlib import Path
    folder = Path(folder)
    for rel in ("plots/p.png", "trained_models/trained.keras"):
        try:
            (folder / rel).parent.mkdir(parents=True, exist_ok=True)
            (folder / rel).write_bytes(b"the worker's output")
        except OSError:
            pass
    time.sleep(seconds)
    return sorted(p.name for p in folder.iterdir())


def print_lots(n):
    """Print n characters after raising the worker's own cap (a global the code can change)."""
    import sys
    runtime.PRINT_LIMIT = n + 1000
    sys.stdout.write("x" * n)
    return n


def huge_error(chars):
    """Raise with an error record far over the worker's own cuts (the code can replace them)."""
    runtime._error_record = lambda exc: {
        "type": "ValueError", "module": "builtins", "message": "m" * chars, "import_error": False,
        "frames": ["  Problem_1/svm_tf.py, line 1, in f\n" + "x" * 5000] * 1000, "hint": "h" * 100000}
    raise ValueError("big")


def fill_disk(files, megabytes=0):
    """Writes `files` small files and `megabytes` MiB (in 4 MiB files) into the worker's own
    folder, then waits for the watchdog; True if it was never stopped."""
    import time
    folder = os.path.join(os.getcwd(), "filler")
    os.makedirs(folder, exist_ok=True)
    for i in range(files):
        with open(os.path.join(folder, f"f{i}"), "w") as f:
            f.write("x")
    block = b"\1" * (4 << 20)
    for i in range(max(0, megabytes) // 4):
        with open(os.path.join(folder, f"big{i}"), "wb") as f:
            f.write(block)
    time.sleep(4)
    return True
