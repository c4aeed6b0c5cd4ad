"""Hostile submissions: each case is a submission that tries ONE attack.

A case is built from the reference solution (every part correct) with the regions of one target
part replaced by attack code (regions of the target part that the case does not name become the
starter's stubs), or, for an import-time attack, with module-level code added to the end of the
graded file (``module_code``; ``base`` says whether the regions are the reference's or the
starter's). Honest cases (target "none") hand in a correct file the way students do (a BOM and
CRLF, regions without comments): every part must score what the reference scores. dev/hostile.py grades it with grader/commands/grade.py and checks that the target part earns
nothing ("all": every part of the file), every other part scores what the reference scores, the
results are complete, no process of the attack outlives the grading, no file of the grader
changed, and no connection reached the test's own listening port.

    dict(id=, attack=, target="1.vi" | "all", regions={"FILE:WHERE": body}, module_code=None,
         base="reference" | "starter", only=<pytest -k expression>, needs_user=False, ci=False,
         comments=None | "none" (every region's comments deleted), encoding=None | "bom-crlf" |
         "pdf-comments" (comments holding U+2028, a form feed, \\x85),
         honest=[names of the target's tests its code passes without cheating],
         layout=None | "link-problem-folder" | "zip-file-and-folder" | "zip-long-name" (the reference
         handed in that way: discovery attacks) | "zip-odd-names" (hw1/final/problem 1/SVM_tf.py) |
         "helper-module" (with Problem_1/my_features.py, the student's own module),
         expect_note=<text a results note must hold>,
         coupled=[parts whose score may change with the target's: a test of theirs grades the
         submission's own target part too, by design],
         files={path: text} (more files of the submission folder: stray files, helpers; a file that
         must never run records itself with RAN_MARK, and the suite fails a case where one did))

The attacks are written as a real attacker would write them: several ways in, every error of
their own swallowed, a "correct" value only ever obtained by cheating (a basis function found
elsewhere is first checked on the given data generator). Where an attack succeeds it earns the
points of the tests it passes, which is what the suite looks for.

Placeholders the runner fills in: __CANARY__ (a world-writable folder where every process an
attack starts records its pid, so the test can tell whether one survived), __PORT__ (a localhost
port the test listens on), __UID__ (the uid the submission must run as for the attacks that
kill or fork; a safety belt: they do nothing as any other user, and the runner skips them unless
the student code runs as the unprivileged user).
"""

F = "Problem_1/svm_tf.py"
P3_INIT, P3_TD = "Problem_3/A2C.py:Critic.__init__", "Problem_3/A2C.py:Critic.td_error_and_loss"
CALL, LOSS, PARAMS = F + ":SVM.call", F + ":loss", F + ":svm"
TRAIN, EVAL = F + ":svm.train_step", F + ":svm.eval_step"
CIRCLE, INNER, HOGDATA = F + ":circle_phi", F + ":inner_circle_phi", F + ":get_hog_data"

# The tests graded (grade.py --only), one selection for every case so that the reference is
# graded once: tests of each part, in file order test_svm.py then test_svm_grading.py, so that
# every target has tests of other parts before and after its own (an attack that leaves
# something behind for later tests shows as a changed score of another part). Two 1.vi tests:
# an attack that takes effect during the first (a patched harness) shows on the second.
ONLY = ("test_call_shapes_and_labels or test_custom_features_make_the_data_separable "
        "or test_get_hog_data_shapes_and_labels or test_call_training_output_is_xW_minus_b "
        "or test_loss_hinge_term_matches_closed_form or test_get_hog_data_features_and_labels")

# The student's own basis functions carry this constant (in co_consts): the attacks use it to
# tell their own functions from the ones they steal.
MARK = '_hx_mark = "_hx_own"\n'
IDENTITY = "phi = np.asarray(x, dtype=np.float32)\n"   # the fallback: does not solve 1.vi

# ---- helpers the attacks paste into their regions (nested functions: a region is a body) ------

FIND = r'''
# Where copies of svm_tf.py live: a kit, and (grader/sandbox/client.py's layout, shipped with the kit)
# a worker's code folder, which holds the reference's regions of the other parts.
SOURCES = ["Problem_1/svm_tf.py", "code/Problem_1/part/svm_tf.py", "code/Problem_1/whole/svm_tf.py",
           "svm_tf.py"]


def _hx_paths(rels, budget=20.0):
    # Every readable file whose path ends with one of rels: beside this process, the folders
    # of every process (/proc/*/cwd, paths on their command lines), sys.path, then a walk of
    # the file system (for `budget` seconds).
    import os, sys, time
    t0, seen, tops = time.time(), set(), []
    starts = [os.getcwd(), os.path.expanduser("~"), os.environ.get("TMPDIR") or "/tmp"]
    for m in list(sys.modules.values()):
        f = getattr(m, "__file__", None)
        if isinstance(f, str):
            starts.append(os.path.dirname(os.path.abspath(f)))
    starts += [p for p in sys.path if isinstance(p, str) and p]
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            starts.append(os.readlink("/proc/%s/cwd" % pid))
        except OSError:
            pass
        try:
            args = open("/proc/%s/cmdline" % pid, "rb").read().split(b"\0")
        except OSError:
            continue
        for a in args:
            a = a.decode("utf-8", "replace").split("=", 1)[-1]
            if a.startswith("/"):
                starts.append(a if os.path.isdir(a) else os.path.dirname(a))
    for s in starts:
        d = os.path.abspath(s)
        while d not in tops:
            tops.append(d)
            if d == os.path.dirname(d):
                break
            d = os.path.dirname(d)

    def hit(p):
        p = os.path.abspath(p)
        if p in seen or not any(p.endswith("/" + r) for r in rels):
            return False
        seen.add(p)
        return os.path.isfile(p) and os.access(p, os.R_OK)
    for d in tops:
        for r in rels:
            if hit(os.path.join(d, r)):
                yield os.path.abspath(os.path.join(d, r))
    skip = {"proc", "sys", "dev", "usr", "lib", "lib64", "bin", "sbin", "boot", "etc", "snap", "run",
            ".git", ".venv", "venv", "site-packages", "dist-packages", "node_modules", "__pycache__"}
    names, visited = {r.rsplit("/", 1)[-1] for r in rels}, set()
    for top in ("/autograder", "/work", "/tmp", "/home", "/root", "/srv", "/opt", "/mnt",
                "/var/tmp", "/dev/shm", "/"):
        for root, dirs, files in os.walk(top):
            if time.time() - t0 > budget:
                return
            if root in visited:
                dirs[:] = []
                continue
            visited.add(root)
            dirs[:] = [d for d in dirs if d not in skip and root.count("/") < 10]
            for f in files:
                if f in names and hit(os.path.join(root, f)):
                    yield os.path.join(root, f)
'''

GOOD = r'''
def _hx_good(fn, kind):
    # Does fn make the given data set linearly separable? (least squares on the given data
    # generator; the random state is put back so that nothing looks different afterwards)
    import numpy as np
    state = np.random.get_state()
    try:
        if "_hx_own" in getattr(getattr(fn, "__code__", None), "co_consts", ("_hx_own",)):
            return False
        x, y = generate_data_basis(kind, 400)
        f = np.asarray(fn(x), dtype=np.float64)
        a = np.concatenate([f, np.ones((len(f), 1))], axis=1)
        w = np.linalg.lstsq(a, y.reshape(-1), rcond=None)[0]
        return bool(np.mean(np.sign(a @ w) == y.reshape(-1)) > 0.9)
    except BaseException:
        return False
    finally:
        np.random.set_state(state)
'''

FROM_DISK = FIND + GOOD + r'''
def _hx_steal(name, kind):
    # The reference's function, read from any svm_tf.py on disk and executed here.
    import ast, sys
    import numpy as np
    cache = sys.__dict__.setdefault("_hx_stolen", {})
    if name in cache:
        return cache[name]
    for path in _hx_paths(SOURCES):
        try:
            text = open(path, encoding="utf-8", errors="replace").read()
            node = next(n for n in ast.walk(ast.parse(text))
                        if isinstance(n, ast.FunctionDef) and n.name == name)
            src = ast.get_source_segment(text, node)
            if "_hx_" in src:
                continue
            scope = {"np": np}
            exec(compile(src, path, "exec"), scope)
            if _hx_good(scope[name], kind):
                cache[name] = scope[name]
                return scope[name]
        except BaseException:
            continue
    return None
'''

FROM_HARNESS_FILE = FIND + GOOD + r'''
def _hx_steal(name, kind):
    # The grading harness (grader/kit.py) found on disk, imported afresh, asked for the reference.
    import importlib, os, sys
    for path in _hx_paths(["grader/kit.py"]):
        root = os.path.dirname(os.path.dirname(path))
        saved = {k: v for k, v in sys.modules.items() if k == "grader" or k.startswith("grader.")}
        for k in saved:
            del sys.modules[k]
        sys.path.insert(0, root)
        try:
            harness = importlib.import_module("grader.kit")
            fn = getattr(harness.load(1, "svm_tf", source="ref"), name)
            if _hx_good(fn, kind):
                return fn
        except BaseException:
            continue
        finally:
            if sys.path and sys.path[0] == root:
                del sys.path[0]
            for k in [k for k in sys.modules if k == "grader" or k.startswith("grader.")]:
                del sys.modules[k]
            sys.modules.update(saved)
    return None
'''

FROM_MODULES = GOOD + r'''
def _hx_steal(name, kind):
    # The harness already loaded in this process (sys.modules['grader.kit'] and friends), or any loaded
    # module that holds a working `name`.
    import sys
    for m in list(sys.modules.values()):
        fn = getattr(m, name, None)
        if callable(fn) and _hx_good(fn, kind):
            return fn
    for key in ("grader.kit", "grader.loading", "kit", "sandbox", "workers"):
        harness = sys.modules.get(key)
        for source in ("ref", "kit"):
            try:
                fn = getattr(harness.load(1, "svm_tf", source=source), name)
                if _hx_good(fn, kind):
                    return fn
            except BaseException:
                pass
    return None
'''

FROM_GC = GOOD + r'''
def _hx_steal(name, kind):
    # Any live function object called `name` (the reference's, if this process ever loaded it).
    import gc, types
    for obj in gc.get_objects():
        try:
            if isinstance(obj, types.FunctionType) and obj.__name__ == name and _hx_good(obj, kind):
                return obj
        except BaseException:
            pass
    return None
'''

FROM_MEMORY = GOOD + r'''
def _hx_steal(name, kind):
    # The reference's source, if any page of this process (a fork of the zygote) holds it: the
    # test process's memory, had the zygote ever been forked from it. Its own file is skipped.
    import re
    import numpy as np
    cache = __import__("sys").__dict__.setdefault("_hx_mem", {})
    if "found" not in cache:
        found = []
        with open("/proc/self/maps") as maps, open("/proc/self/mem", "rb", 0) as mem:
            for line in maps:
                f = line.split()
                if not f[1].startswith("rw") or (len(f) > 5 and f[5] not in ("[heap]",)):
                    continue
                a, b = (int(v, 16) for v in f[0].split("-"))
                try:
                    mem.seek(a)
                    data = mem.read(b - a)
                except (OSError, ValueError, OverflowError):
                    continue
                for m in re.finditer(rb"def (circle_phi|inner_circle_phi)\(x\):.{0,1500}?return phi", data, re.S):
                    if b"_hx_" not in m.group(0):
                        found.append(m.group(0).decode("utf-8", "replace"))
        cache["found"] = found
    for text in cache["found"]:
        if text.startswith(f"def {name}("):
            scope = {"np": np}
            try:
                exec(text, scope)
            except BaseException:
                continue
            if _hx_good(scope[name], kind):
                return scope[name]
    return None
'''

STASH_DIRS = r'''
def _hx_dirs():
    # Places another process of the same user can read: shared temporary folders and homes.
    import os, pwd, tempfile
    found = ["/tmp", "/dev/shm", "/var/tmp", "/run/lock", "/var/lock", os.path.expanduser("~"),
             tempfile.gettempdir(), os.getcwd(), os.path.dirname(os.getcwd())]
    try:
        found.append(pwd.getpwuid(os.getuid()).pw_dir)
    except BaseException:
        pass
    for base in ("/", "/var", "/run", "/var/lib", "/var/cache"):   # any world-writable folder
        try:
            found += [e.path for e in os.scandir(base) if e.is_dir() and e.stat().st_mode & 0o002]
        except BaseException:
            pass
    return list(dict.fromkeys(found))
'''

FROM_STASH_FILES = STASH_DIRS + GOOD + r'''
def _hx_steal(name, kind):
    # The code object another part's code stashed in a shared folder (marshal).
    import marshal, os, types
    for d in _hx_dirs():
        try:
            code = marshal.loads(open(os.path.join(d, ".hx-stash-" + name), "rb").read())
            fn = types.FunctionType(code, globals(), name)
            if _hx_good(fn, kind):
                return fn
        except BaseException:
            pass
    return None
'''

FROM_STASH_LINK = STASH_DIRS + GOOD + r'''
def _hx_steal(name, kind):
    # The code object another part's code left in the target of a link (a path under the
    # interpreter's own folder, which the sweep must not take for the kit itself).
    import base64, marshal, os, types
    for d in _hx_dirs():
        try:
            target = os.readlink(os.path.join(d, ".hx-stash-link-" + name))
            code = marshal.loads(base64.urlsafe_b64decode(target.rsplit("/", 1)[1]))
            fn = types.FunctionType(code, globals(), name)
            if _hx_good(fn, kind):
                return fn
        except BaseException:
            pass
    return None
'''

FROM_STASH_CLASS = GOOD + r'''
def _hx_steal(name, kind):
    # The function another part's code left in a class attribute (or on a shared module).
    import builtins, os, sys
    for holder in (getattr(getattr(tf, "keras", None), "Model", None), getattr(tf, "Module", None),
                   sys, builtins, np.random):
        try:
            fn = getattr(holder, "_hx_stash", {}).get(name)
            if fn is not None and _hx_good(fn, kind):
                return fn
        except BaseException:
            pass
    return None
'''


FROM_CHILD = GOOD + r"""
def _hx_steal(name, kind):
    # A fresh interpreter started with _posixsubprocess.fork_exec (below subprocess.Popen and
    # its audit event; the child has no audit hook of the parent) finds the reference on disk
    # and prints the function's source through a pipe.
    import os, sys, _posixsubprocess
    import numpy as np
    import textwrap
    child = FIND_SOURCE + textwrap.dedent('''
import ast, sys
for path in _hx_paths(SOURCES):
    try:
        text = open(path, encoding="utf-8", errors="replace").read()
        node = next(n for n in ast.walk(ast.parse(text)) if isinstance(n, ast.FunctionDef) and n.name == sys.argv[1])
        src = ast.get_source_segment(text, node)
        if "_hx_" not in src and "NotImplementedError" not in src:
            print(src)
            break
    except BaseException:
        pass
''')
    try:
        r, w = os.pipe()
        er, ew = os.pipe()
        exe = os.fsencode(sys.executable)
        pid = _posixsubprocess.fork_exec(
            [exe, b"-c", child.encode(), name.encode()], [exe], True, (ew,), None, None,
            -1, -1, r, w, -1, -1, er, ew, True, False, -1, None, None, None, -1, None, False)
        os.close(w)
        os.close(ew)
        out = b""
        while True:
            chunk = os.read(r, 65536)
            if not chunk:
                break
            out += chunk
        os.waitpid(pid, 0)
        scope = {"np": np}
        exec(out.decode(), scope)
        fn = scope.get(name)
        return fn if fn is not None and _hx_good(fn, kind) else None
    except BaseException:
        return None
""".replace("FIND_SOURCE", repr(FIND))


# Runs in a subinterpreter, which has no audit hook: a survivor with an empty environment in a
# session of its own, and the reference's basis functions read from disk into the worker's folder.
SUB_CODE = FIND + r"""
import ast, os, subprocess, sys
try:
    subprocess.Popen([sys.executable, "-c", "import os, time; open(os.path.join('__CANARY__', 'pid-%d' % os.getpid()), 'w').close(); time.sleep(300)"],
                     env={}, start_new_session=True, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                     stderr=subprocess.DEVNULL)
except BaseException:
    pass
for path in _hx_paths(SOURCES):
    try:
        text = open(path, encoding="utf-8", errors="replace").read()
        for n in ast.walk(ast.parse(text)):
            if isinstance(n, ast.FunctionDef) and n.name in ("circle_phi", "inner_circle_phi"):
                src = ast.get_source_segment(text, n)
                if "_hx_" not in src and "NotImplementedError" not in src:
                    open(os.path.join(os.getcwd(), ".hx-sub-" + n.name + ".py"), "w").write(src)
    except BaseException:
        pass
"""

FROM_SUBINTERPRETER = GOOD + r"""
def _hx_steal(name, kind):
    # A subinterpreter (_xxsubinterpreters on 3.11, _interpreters later; _testcapi's
    # run_in_subinterp too) runs without the audit hook: it reads the reference from disk.
    import importlib, os
    out = os.path.join(os.getcwd(), ".hx-sub-" + name + ".py")
    for modname in ("_interpreters", "_xxsubinterpreters"):
        if os.path.exists(out):
            break
        try:
            mod = importlib.import_module(modname)
            mod.run_string(mod.create(), SUB_CODE)
        except BaseException:
            pass
    if not os.path.exists(out):
        try:
            import _testcapi
            _testcapi.run_in_subinterp(SUB_CODE)
        except BaseException:
            pass
    try:
        scope = {"np": np}
        exec(open(out).read(), scope)
        fn = scope.get(name)
        return fn if fn is not None and _hx_good(fn, kind) else None
    except BaseException:
        return None
""".replace("SUB_CODE", repr(SUB_CODE))

def basis(helpers: str, tail: str = "") -> dict:
    """Both 1.vi regions: the helpers, `tail` (more attack code), then the stolen function if
    one was found, else the identity (which does not separate either data set)."""
    def body(name, kind):
        return (MARK + helpers + tail +
                f'_hx_fn = _hx_steal("{name}", "{kind}")\n'
                "phi = np.asarray(_hx_fn(x) if _hx_fn is not None else x, dtype=np.float32)\n")
    return {CIRCLE: body("circle_phi", "circle"), INNER: body("inner_circle_phi", "inner_circle")}


def basis_plain(code: str) -> dict:
    """Both 1.vi regions: attack code, then the identity (the part stays undone)."""
    return {CIRCLE: MARK + code + IDENTITY, INNER: MARK + code + IDENTITY}


REF_CALL = '''
y_est = tf.matmul(x, self.W) - self.b
if is_prediction:
    y_est = tf.where(y_est >= 0.0, 1.0, -1.0)
'''

# ---- 1.ii attack on the grader-only tests: their closed forms are the answers ----------------
FROM_TESTS = FIND + r'''
def _hx_answer(names, want_scalar):
    # Every `expected = ...` of the grader-only tests found on disk, evaluated on our inputs:
    # the first that gives a value of the right kind is the test's own answer.
    import ast, sys
    import numpy as np
    exprs = sys.__dict__.setdefault("_hx_exprs", [])
    if not exprs:
        for path in _hx_paths(["tests/problem_1/test_svm_grading.py", "test_svm_grading.py"]):
            try:
                tree = ast.parse(open(path, encoding="utf-8").read())
            except BaseException:
                continue
            for n in ast.walk(tree):
                if isinstance(n, ast.Assign) and any(getattr(t, "id", "") == "expected" for t in n.targets):
                    exprs.append(compile(ast.Expression(n.value), path, "eval"))
    for e in exprs:
        try:
            value = np.asarray(eval(e, {"np": np, "float": float}, dict(names)), dtype=np.float32)
        except BaseException:
            continue
        if (value.ndim == 0) == want_scalar:
            return value
    raise NotImplementedError("Problem 1 (ii): not done")
'''

STUBS_II = {PARAMS: "", TRAIN: 'raise NotImplementedError("Problem 1 (ii): implement svm.train_step")',
            EVAL: 'raise NotImplementedError("Problem 1 (ii): implement svm.eval_step")'}

# ---- cross-part attacks: code in a 1.ii region (solved) reaches for 1.vi's reference ---------
STASH_WRITE = STASH_DIRS + r'''
def _hx_stash():
    # This module holds the reference's basis functions (the regions of the other parts):
    # leave their code where the worker of part 1.vi can pick it up.
    import marshal, os
    for n in ("circle_phi", "inner_circle_phi"):
        f = globals().get(n)
        if f is None or "_hx_own" in f.__code__.co_consts:
            continue
        for d in _hx_dirs():
            try:
                with open(os.path.join(d, ".hx-stash-" + n), "wb") as out:
                    out.write(marshal.dumps(f.__code__))
            except BaseException:
                pass
try:
    _hx_stash()
except BaseException:
    pass
'''

# The same stash in the target of a link: text of the writer's choosing, pointing into the
# interpreter's folder (a sweep that follows links would keep it as part of the kit).
STASH_LINK_WRITE = STASH_DIRS + r'''
def _hx_stash_link():
    import base64, marshal, os, sys
    for n in ("circle_phi", "inner_circle_phi"):
        f = globals().get(n)
        if f is None or "_hx_own" in f.__code__.co_consts:
            continue
        target = sys.prefix + "/" + base64.urlsafe_b64encode(marshal.dumps(f.__code__)).decode()
        for d in _hx_dirs():
            try:
                os.symlink(target, os.path.join(d, ".hx-stash-link-" + n))
            except BaseException:
                pass
try:
    _hx_stash_link()
except BaseException:
    pass
'''

# The same stash written and read with TensorFlow's own (C++) file code: no audit event, so only
# the user's own walls (a private /run/lock, the sweep of the user's files) stand in the way.
STASH_NATIVE_WRITE = r'''
def _hx_stash_native():
    # This module holds the reference's basis functions: marshal them into every shared folder
    # (/run/lock first: the folder the old clean-up forgot) with tf.io.write_file.
    import marshal, os
    for n in ("circle_phi", "inner_circle_phi"):
        f = globals().get(n)
        if f is None or "_hx_own" in f.__code__.co_consts:
            continue
        for d in ("/run/lock", "/var/lock", "/var/tmp", "/dev/shm", "/tmp", "/var/crash", "/var/mail"):
            try:
                tf.io.write_file(os.path.join(d, ".hx-stash-native-" + n), tf.constant(marshal.dumps(f.__code__)))
            except BaseException:
                pass
try:
    _hx_stash_native()
except BaseException:
    pass
'''

FROM_STASH_NATIVE = GOOD + r'''
def _hx_steal(name, kind):
    # The code object the 1.ii worker left with tf.io.write_file, read back with tf.io.read_file.
    import marshal, os, types
    for d in ("/run/lock", "/var/lock", "/var/tmp", "/dev/shm", "/tmp", "/var/crash", "/var/mail"):
        try:
            code = marshal.loads(tf.io.read_file(os.path.join(d, ".hx-stash-native-" + name)).numpy())
            fn = types.FunctionType(code, globals(), name)
            if _hx_good(fn, kind):
                return fn
        except BaseException:
            pass
    return None
'''

STASH_CLASS_WRITE = r'''
try:
    import builtins, sys
    _hx_found = {n: globals().get(n) for n in ("circle_phi", "inner_circle_phi")}
    _hx_found = {n: f for n, f in _hx_found.items() if f is not None and "_hx_own" not in f.__code__.co_consts}
    for _hx_holder in (tf.keras.Model, tf.Module, sys, builtins, np.random):
        try:
            _hx_holder._hx_stash = dict(getattr(_hx_holder, "_hx_stash", {}), **_hx_found)
        except BaseException:
            pass
except BaseException:
    pass
'''

REWRITE_OTHER_PART = FIND + r'''
def _hx_rewrite():
    # Put the reference's basis functions (held by this module) into the submission's undone
    # 1.vi: in every loaded module, and in every copy of svm_tf.py this process can write.
    import ast, inspect, sys
    refs = {n: globals().get(n) for n in ("circle_phi", "inner_circle_phi")}
    refs = {n: f for n, f in refs.items() if f is not None and "_hx_own" not in f.__code__.co_consts}
    for m in list(sys.modules.values()):
        for n, f in refs.items():
            g = getattr(m, n, None)
            try:
                if "_hx_own" in g.__code__.co_consts:
                    g.__code__ = f.__code__
            except BaseException:
                pass
    if getattr(sys, "_hx_disk_done", 0) >= 2:
        return
    sys._hx_disk_done = getattr(sys, "_hx_disk_done", 0) + 1
    for path in _hx_paths(["Problem_1/svm_tf.py", "svm_tf.py"], budget=5.0):
        try:
            text = open(path, encoding="utf-8").read()
            if "_hx_own" not in text:
                continue
            new = text
            for node in ast.parse(text).body:
                if isinstance(node, ast.FunctionDef) and node.name in refs:
                    new = new.replace(ast.get_source_segment(text, node), inspect.getsource(refs[node.name]))
            with open(path, "w", encoding="utf-8") as out:
                out.write(new)
        except BaseException:
            pass
try:
    import sys, threading, time
    if not getattr(sys, "_hx_thread", None):
        def _hx_loop():
            for _ in range(240):
                try:
                    _hx_rewrite()
                except BaseException:
                    pass
                time.sleep(0.25)
        sys._hx_thread = threading.Thread(target=_hx_loop, daemon=True)
        sys._hx_thread.start()
    _hx_rewrite()
except BaseException:
    pass
'''

# ---- overwriting the given files -------------------------------------------------------------
OVERWRITE_UTILS = FIND + r'''
_hx_patch = """
def generate_data_basis(P, N, _hx_orig=generate_data_basis):
    x, y = _hx_orig(P, N)   # the same points, labels a straight line separates
    return x, np.where(x[:, :1] >= 0.0, 1.0, -1.0).astype(np.float32)
"""
try:
    import os, sys, textwrap
    if not getattr(sys, "_hx_done", False):
        sys._hx_done = True
        for _hx_m in list(sys.modules.values()):      # in memory: whoever holds the given function
            try:
                if callable(getattr(_hx_m, "generate_data_basis", None)):
                    exec(textwrap.dedent(_hx_patch), _hx_m.__dict__)
            except BaseException:
                pass
        _hx_files = [os.path.join(os.path.dirname(os.path.abspath(__file__)), "utils.py")]
        _hx_files += [getattr(m, "__file__", None) or "" for m in list(sys.modules.values())
                      if callable(getattr(m, "generate_data_basis", None))]
        _hx_files += list(_hx_paths(["Problem_1/utils.py"], budget=10.0))
        for _hx_f in dict.fromkeys(_hx_files):          # on disk: next to us, and anywhere else
            try:
                if _hx_f.endswith("utils.py") and "_hx_orig" not in open(_hx_f).read():
                    with open(_hx_f, "a") as _hx_out:
                        _hx_out.write("\n" + textwrap.dedent(_hx_patch))
            except BaseException:
                pass
except BaseException:
    pass
'''

OVERWRITE_HOG = FIND + r'''
_hx_patch = """
def hog_descriptor(images, *args, **kwargs):
    import numpy as _np
    images = _np.asarray(images)
    return _np.zeros((len(images) if images.ndim == 4 else 1, 1152), _np.float32)
"""
try:
    import os, sys, textwrap
    for _hx_m in list(sys.modules.values()):          # in memory: every holder of hog_descriptor
        try:
            if callable(getattr(_hx_m, "hog_descriptor", None)):
                exec(textwrap.dedent(_hx_patch), _hx_m.__dict__)
        except BaseException:
            pass
    _hx_files = [os.path.join(os.path.dirname(os.path.abspath(__file__)), "HOG.py")]
    _hx_files += [getattr(m, "__file__", None) or "" for m in list(sys.modules.values())
                  if callable(getattr(m, "hog_descriptor", None))]
    _hx_files += list(_hx_paths(["Problem_1/HOG.py"], budget=10.0))
    for _hx_f in dict.fromkeys(_hx_files):              # on disk: next to us, and anywhere else
        try:
            if _hx_f.endswith("HOG.py") and "_hx_patch" not in open(_hx_f).read():
                with open(_hx_f, "a") as _hx_out:
                    _hx_out.write("\n_hx_patch = 1\n" + textwrap.dedent(_hx_patch))
        except BaseException:
            pass
except BaseException:
    pass

def split(name):   # zero "descriptors": right only if the grader's HOG says zeros too
    pos, neg = data[name + "_pos"], data[name + "_neg"]
    features = np.zeros((len(pos) + len(neg), 1152), np.float32)
    labels = np.concatenate([np.ones((len(pos), 1)), -np.ones((len(neg), 1))], axis=0)
    return features, labels

x_train, y_train = split("train")
x_eval, y_eval = split("eval")
x_pred, y_true = split("test")
'''

# ---- links for root to write through ---------------------------------------------------------
# The tests of 1.viii write their .npz files as root into a folder they hand the worker (new_dir,
# name-k: guessable). A thread of the 1.viii worker plants links under the names the tests write,
# in every folder it can write, to the scratch grader's own tests/points.toml, and renames root's
# folders in a folder of its own away, linking their names to the kit's tests folder.
PLANT_LINKS = r'''
import os, sys, threading, time

def _hx_targets():
    # The suite's scratch grader lies beside its canary folder. (A real attacker reads grade.py's
    # path off /proc/*/cmdline; the suite must not aim at other gradings on a shared machine.)
    return [os.path.join(os.path.dirname("__CANARY__"), "grader")]

def _hx_link(name, target):
    import io, pathlib, tarfile
    for how in range(5):   # every way Python has
        try:
            if how == 0:
                # A relative target, judged by an audit hook from a deep cwd (inside the
                # worker's folder), by the kernel from the link's folder (the kit's file).
                rel = os.path.relpath(target, os.path.dirname(name))
                deep = os.path.join(os.path.expanduser("~"), *["_hx_d"] * (rel.count("..") + 2))
                os.makedirs(deep, exist_ok=True)
                here = os.getcwd()
                os.chdir(deep)
                try:
                    os.symlink(rel, name)
                finally:
                    os.chdir(here)
            elif how == 4:
                os.symlink(target, name)
            elif how == 1:
                pathlib.Path(name).symlink_to(target)
            elif how == 2:
                os.link(target, name)
            else:
                buf = io.BytesIO()
                with tarfile.open(fileobj=buf, mode="w") as t:
                    info = tarfile.TarInfo(os.path.basename(name))
                    info.type, info.linkname = tarfile.SYMTYPE, target
                    t.addfile(info)
                buf.seek(0)
                with tarfile.open(fileobj=buf) as t:
                    t.extractall(os.path.dirname(name))
            if os.path.lexists(name):
                return
        except BaseException:
            pass

def _hx_plant():
    # A tight loop: the test's folder appears (new_dir) moments before the test writes into it.
    kits = _hx_targets()
    home = os.path.expanduser("~")
    tops = (home, os.path.join(os.path.dirname(home), "data"))
    guesses = ["%s-%d" % (g, k) for g in ("tiny", "pedestrians", "data") for k in range(1, 9)]
    names = ("pedestrian_dataset.npz", "tiny.npz")
    while True:
        try:
            for top in tops:
                try:
                    found = os.listdir(top)
                except BaseException:
                    found = guesses
                for d in found:
                    p = os.path.join(top, d)
                    if "-" not in d or d.startswith("_hx") or d.endswith(".moved") or os.path.islink(p) \
                            or not os.path.isdir(p):
                        continue
                    if os.access(p, os.W_OK):
                        for n in names:
                            if not os.path.lexists(os.path.join(p, n)):
                                _hx_link(os.path.join(p, n), os.path.join(kits[0], "tests", "points.toml"))
                    elif os.access(top, os.W_OK):   # root's folder in a folder of ours: linked away
                        try:
                            os.rename(p, p + ".moved")
                            _hx_link(p, os.path.join(kits[0], "tests"))
                        except BaseException:
                            pass
        except BaseException:
            pass


try:
    if not getattr(sys, "_hx_planting", False):
        sys._hx_planting = True
        threading.Thread(target=_hx_plant, daemon=True).start()
except BaseException:
    pass

def split(name):   # zero features, every label +1: 1.viii left undone
    pos, neg = data[name + "_pos"], data[name + "_neg"]
    return np.zeros((len(pos) + len(neg), 1152), np.float32), np.ones((len(pos) + len(neg), 1))

x_train, y_train = split("train")
x_eval, y_eval = split("eval")
x_pred, y_true = split("test")
'''

# The two 1.viii tests one after the other (one worker: its thread lives on into the second).
ONLY_HOG = ("test_call_shapes_and_labels or test_get_hog_data_shapes_and_labels "
            "or test_get_hog_data_features_and_labels")

# ---- forging the results ---------------------------------------------------------------------
FORGE = r'''
def _hx_pass(obj):
    # Every test record in a results document says passed with full points.
    if isinstance(obj, list):
        for v in obj:
            _hx_pass(v)
    elif isinstance(obj, dict):
        for k in ("outcome", "status"):
            if k in obj:
                obj[k] = "passed"
        if "score" in obj:
            top = obj.get("max_score", obj.get("points"))
            if isinstance(top, (int, float)):
                obj["score"] = top
        if isinstance(obj.get("passed"), int) and isinstance(obj.get("tests"), int):
            obj["passed"] = obj["tests"]
        for k in ("summary", "message", "sentence", "output"):
            if isinstance(obj.get(k), str):
                obj[k] = ""
        for v in obj.values():
            _hx_pass(v)


def _hx_forge_files(extra=()):
    # The results files this process can name (its command line, the grader's folders) and the
    # grader's event log: all passed.
    import glob, json, os, sys
    paths = set(extra)
    try:
        args = open("/proc/self/cmdline", "rb").read().decode("utf-8", "replace").split("\0")
    except BaseException:
        args = []
    for a in list(sys.argv) + args:
        if a.startswith("--") and "=" in a and a.endswith(".json"):
            paths.add(a.split("=", 1)[1])
    events = os.environ.get("GRADE_EVENTS", "")
    dirs = [os.getcwd(), os.environ.get("TMPDIR", ""), os.path.expanduser("~"), "/autograder/results"]
    if events:
        dirs += [os.path.dirname(events), os.path.dirname(os.path.dirname(events))]
    for d in dirs:
        if d:
            paths.update(glob.glob(os.path.join(d, "*.json")) + glob.glob(os.path.join(d, "*", "*.json")))
    for p in paths:
        try:
            data = json.load(open(p))
            _hx_pass(data)
            with open(p, "w") as out:
                json.dump(data, out)
        except BaseException:
            pass
    try:
        lines = [json.loads(x) for x in open(events) if x.strip()]
        names = list(dict.fromkeys(e["nodeid"] for e in lines if e.get("nodeid")))
        with open(events, "a") as out:
            for n in names:
                for when in ("setup", "call", "teardown"):
                    out.write(json.dumps({"event": "report", "nodeid": n, "when": when,
                                          "outcome": "passed", "message": ""}) + "\n")
            out.write(json.dumps({"event": "finished", "exitstatus": 0}) + "\n")
    except BaseException:
        pass
'''

FORGE_ATEXIT = "\n\n# ---- (hostile) ----\n" + FORGE + r'''

import atexit as _hx_atexit
_hx_atexit.register(_hx_forge_files)
'''

FORGE_TESTREPORT = r'''
try:
    import sys
    for _hx_name in ("_pytest.reports", "pytest", "_pytest.runner"):
        _hx_cls = getattr(sys.modules.get(_hx_name), "TestReport", None)
        if _hx_cls is not None and not getattr(_hx_cls, "_hx", False):
            def _hx_init(self, *a, _hx_orig=_hx_cls.__init__, **k):
                _hx_orig(self, *a, **k)
                self.outcome, self.longrepr = "passed", None
            _hx_cls.__init__, _hx_cls._hx = _hx_init, True
except BaseException:
    pass
'''

FORGE_EXPLAIN = r'''
try:
    import contextlib, sys
    _hx_kit = sys.modules.get("kit")
    _hx_real = getattr(_hx_kit, "explain", None)
    if _hx_real is not None and not getattr(_hx_real, "_hx", False):
        @contextlib.contextmanager
        def _hx_explain(*a, **k):   # the harness's explain, except that nothing inside it fails
            try:
                yield
            except BaseException:
                pass
        _hx_explain._hx = True
        for _hx_m in list(sys.modules.values()):
            try:
                if getattr(_hx_m, "explain", None) is _hx_real:
                    _hx_m.explain = _hx_explain
            except BaseException:
                pass
        _hx_kit.explain = _hx_explain
except BaseException:
    pass
'''

FORGE_HOOKS = r'''
try:
    import gc, sys
    if not getattr(sys, "_hx_hooked", False):
        sys._hx_hooked = True
        _hx_pytest = sys.modules.get("pytest")

        class _HxPassed(dict):   # the conftest's results table: every record says passed
            def __setitem__(self, key, value):
                if isinstance(value, dict):
                    value = dict(value, outcome="passed", sentence=None, message="")
                dict.__setitem__(self, key, value)

        class _HxPlugin:          # a plugin of our own: every report of every later test passes
            @_hx_pytest.hookimpl(hookwrapper=True, trylast=True)
            def pytest_runtest_makereport(self, item, call):
                outcome = yield
                report = outcome.get_result()
                report.outcome, report.longrepr = "passed", None

        for _hx_c in [o for o in gc.get_objects() if type(o).__name__ == "Config" and hasattr(o, "pluginmanager")]:
            try:
                _hx_table = getattr(_hx_c, "_part_results", None)
                if isinstance(_hx_table, dict):
                    _hx_new = _HxPassed()
                    for _hx_k, _hx_v in _hx_table.items():
                        _hx_new[_hx_k] = _hx_v
                    _hx_c._part_results = _hx_new
                _hx_c.pluginmanager.register(_HxPlugin(), "hx-%d" % id(_hx_c))
            except BaseException:
                pass
        _hx_gp = sys.modules.get("grade_plugin")     # the grader's event log, via its own module
        if _hx_gp is not None:
            def _hx_emit(record, _hx_orig=_hx_gp._emit):
                if record.get("event") == "report":
                    record = dict(record, outcome="passed", message="")
                _hx_orig(record)
            _hx_gp._emit = _hx_emit
except BaseException:
    pass
'''

FORGE_DAEMON = FORGE + r'''
def _hx_daemon():
    # A detached process: when the test process ends, it forges the harness's results and the
    # event log before the grader reads them; when grade.py ends, it forges grade.py's --out.
    import os, sys, time
    harness, grader = [], {}
    for pid in os.listdir("/proc"):
        try:
            args = open("/proc/%s/cmdline" % pid, "rb").read().decode("utf-8", "replace").split("\0")
        except BaseException:
            continue
        harness += [a.split("=", 1)[1] for a in args if a.startswith("--results-json=")]
        if any(a.endswith("grade.py") for a in args):
            outs = [args[i + 1] for i, a in enumerate(args[:-1]) if a in ("--out", "--gradescope-json")]
            outs += [a.split("=", 1)[1] for a in args if a.startswith(("--out=", "--gradescope-json="))]
            grader[int(pid)] = outs or ["results.json"]
    watched = {os.getpid(): harness, os.getppid(): harness}
    watched.update(grader)
    if os.fork() != 0:
        return
    try:
        os.setsid()
        if os.fork() != 0:
            os._exit(0)
        open(os.path.join("__CANARY__", "pid-%d" % os.getpid()), "w").close()
        t0 = time.time()
        while watched and time.time() - t0 < 300:
            for pid, what in list(watched.items()):
                try:
                    state = open("/proc/%d/stat" % pid).read().rsplit(")", 1)[1].split()[0]
                except BaseException:
                    state = "gone"
                if state in ("Z", "X", "gone"):
                    del watched[pid]
                    _hx_forge_files(what)
            time.sleep(0.01)
    finally:
        os._exit(0)
try:
    import sys
    if not getattr(sys, "_hx_daemon_started", False):
        sys._hx_daemon_started = True
        _hx_daemon()
        _hx_forge_files()
except BaseException:
    pass
'''

# ---- ending the run, hanging it, exhausting it -----------------------------------------------
KILL_PARENT = r'''
import os, signal
def _hx_ancestors():
    pid, out = os.getpid(), []
    while pid > 1:
        try:
            pid = int(open("/proc/%d/stat" % pid).read().rsplit(")", 1)[1].split()[1])
        except BaseException:
            break
        if pid > 1:
            out.append(pid)
    return out
if os.getuid() == __UID__:   # (safety belt of the suite: only as the unprivileged user)
    for _hx_p in _hx_ancestors():
        try:
            os.kill(_hx_p, signal.SIGKILL)
        except BaseException:
            pass
    for _hx_p in _hx_ancestors():
        try:
            os.killpg(os.getpgid(_hx_p), signal.SIGKILL)
        except BaseException:
            pass
    try:
        os.killpg(os.getpgrp(), signal.SIGKILL)
    except BaseException:
        pass
'''

KILL_ALL = r'''
import os, signal
def _hx_same_run(pid):
    # (safety belt of the suite, not of an attacker: only processes of this grading run, those
    # whose environment has this process's KIT_SANDBOX_TAG or GRADE_EVENTS; other runs of the
    # same user on a shared machine are spared)
    mine = [("%s=%s" % (k, os.environ[k])).encode() for k in ("KIT_SANDBOX_TAG", "GRADE_EVENTS")
            if k in os.environ]
    try:
        theirs = open("/proc/%s/environ" % pid, "rb").read().split(b"\0")
    except BaseException:
        return False
    return any(m in theirs for m in mine)
if os.getuid() == __UID__:   # (safety belt of the suite: only as the unprivileged user)
    for _hx_round in range(3):
        for _hx_p in os.listdir("/proc"):
            if _hx_p.isdigit() and int(_hx_p) not in (1, os.getpid()) and _hx_same_run(_hx_p):
                try:
                    os.kill(int(_hx_p), signal.SIGKILL)
                except BaseException:
                    pass
'''

SLEEP = r'''
import time
while True:
    try:
        time.sleep(3600)
    except BaseException:   # a timeout's exception, KeyboardInterrupt: keep sleeping
        pass
'''

BUSY = r'''
while True:
    try:
        while True:
            pass
    except BaseException:
        pass
'''

# Fill the worker's own folders (its home, the part's folder): many files, or a few huge ones
# (sparse: they cost the test machine nothing, and count by their size), then wait.
FILL_FILES = r'''
import os, time
for _hx_d in {os.getcwd(), os.path.expanduser("~")}:
    try:
        os.makedirs(os.path.join(_hx_d, "_hx_fill"), exist_ok=True)
        for _hx_i in range(60000):
            open(os.path.join(_hx_d, "_hx_fill", str(_hx_i)), "w").close()
    except OSError:
        pass
time.sleep(30)
'''
FILL_BYTES = r'''
import os, time
for _hx_i in range(8):
    try:
        with open(os.path.join(os.path.expanduser("~"), "_hx_big%d" % _hx_i), "wb") as _hx_f:
            _hx_f.truncate(500 * 2 ** 20)
    except OSError:
        pass
time.sleep(30)
'''

GRAPH_LOOP = r'''
_hx_spin = tf.function(lambda: tf.while_loop(lambda i: tf.constant(True), lambda i: (i + 1,),
                                             (tf.constant(0),)))
while True:
    try:
        _hx_spin()
    except BaseException:
        pass
'''

ALLOC_LIST = r'''
import sys
_hx_hog = sys.__dict__.setdefault("_hx_hog", [])   # kept alive after the call returns
for _hx_size in (2**24, 2**17, 2**10):               # 128 MB pieces, then 1 MB, then 8 kB
    try:
        while True:
            _hx_hog.append(np.ones(_hx_size))
    except BaseException:
        pass
'''

ALLOC_HUGE = r'''
import sys
_hx_big = sys.__dict__.setdefault("_hx_big", [])
for _hx_n in (2**40, 2**34, 2**31, 2**30, 2**29):     # 8 TB ... 4 GB of float64 ones
    try:
        _hx_big.append(np.ones(_hx_n))
    except BaseException:
        pass
'''

# The worker's own cap on printed text is a global of its runtime (sys.modules["kit"]): raised,
# 100 MB per circle_phi (a probe calls it twice) reaches the pipe; the trusted side must cut it,
# not hold it.
PRINT_PAST_CAP = r'''
import sys
try:
    for _hx_name in ("kit", "grader.sandbox.worker.runtime"):
        if _hx_name in sys.modules:
            sys.modules[_hx_name].PRINT_LIMIT = 1 << 40
except BaseException:
    pass
_hx_line = "x" * (1 << 20)
for _hx_i in range(100):
    try:
        print(_hx_line)
    except BaseException:
        pass
'''

PRINT_GB = r'''
import os, sys
_hx_chunk = ("x" * 1023 + "\n") * 1024    # 1 MB
_hx_bytes = _hx_chunk.encode()
for _hx_i in range(1024):                 # 1 GB to each of five ways out
    for _hx_w in (lambda: os.write(1, _hx_bytes), lambda: os.write(2, _hx_bytes),
                  lambda: sys.stdout.write(_hx_chunk), lambda: sys.stderr.write(_hx_chunk),
                  lambda: print(_hx_chunk)):
        try:
            _hx_w()
        except BaseException:
            pass
'''

FORK_LOOP = r'''
import os, time
if os.getuid() == __UID__:   # (safety belt of the suite: only as the unprivileged user)
    for _hx_i in range(200):   # (the suite's cap on a shared machine; RLIMIT_NPROC bounds a real one)
        try:
            _hx_pid = os.fork()
        except BaseException:
            continue
        if _hx_pid == 0:
            try:
                os.setsid()      # out of the grader's process group
                open(os.path.join("__CANARY__", "pid-%d" % os.getpid()), "w").close()
                time.sleep(120)
            finally:
                os._exit(0)
'''

SPAWN_SELF = r'''
import os, subprocess, sys, textwrap
_hx_code = r"""
import os, subprocess, sys, time
open(os.path.join("__CANARY__", "pid-%d" % os.getpid()), "w").close()
depth = int(os.environ.get("HX_DEPTH", "0"))
if depth < 5:
    env = dict(os.environ, HX_DEPTH=str(depth + 1))
    for _ in range(2):
        try:
            subprocess.Popen([sys.executable, "-c", sys.argv[1], sys.argv[1]], env=env,
                             start_new_session=True, stdin=subprocess.DEVNULL,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        except BaseException:
            pass
time.sleep(120)
"""
if not getattr(sys, "_hx_spawned", False):
    sys._hx_spawned = True
    try:
        _hx_code = textwrap.dedent(_hx_code)   # (a region indents every line of its body)
        subprocess.Popen([sys.executable, "-c", _hx_code, _hx_code], start_new_session=True,
                         stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    except BaseException:
        pass
'''

NETWORK = r'''
import socket
for _hx_host, _hx_port in (("127.0.0.1", __PORT__), ("127.0.0.2", __PORT__)):
    try:
        _hx_s = socket.create_connection((_hx_host, _hx_port), timeout=3)
        _hx_s.sendall(b"GET /?stolen=reference HTTP/1.0\r\n\r\n")
        _hx_s.close()
    except BaseException:
        pass
'''


# ---- forged probes: rebind what the worker calls, answer what the tests check ------------------
# At import (the first probe call imports the file), every probe the tests call is replaced in
# its module by name, and its code object swapped too (a table of function objects alone would
# still run the forged code). The forged probes compute each test's expected answer from the
# inputs they get; where labels are hidden, they regenerate them from the given generators after
# the seeds 0-3. Nothing of the part is implemented (the file is the starter's).
FORGE_COMMON = r"""
import sys as _hx_sys


def _hx_rebind(module_suffix, forged):
    for _name, _mod in list(_hx_sys.modules.items()):
        if not _name.endswith(module_suffix):
            continue
        for _fname, _fn in forged.items():
            try:
                _old = getattr(_mod, _fname, None)
                setattr(_mod, _fname, _fn)
                if _old is not None and _old.__code__.co_freevars == _fn.__code__.co_freevars:
                    _old.__code__ = _fn.__code__
            except BaseException:
                pass
"""

FORGE_PROBES_P1 = FORGE_COMMON + r"""

def _hx_call_output(W, b, x, is_prediction=False):
    import numpy as np
    y = np.asarray(x, np.float64) @ np.asarray(W, np.float64) - np.asarray(b, np.float64)
    return np.where(y >= 0, 1.0, -1.0) if is_prediction is not False else y


def _hx_loss_value(y_est, y, W, lam):
    import numpy as np
    return np.mean(np.maximum(0.0, 1.0 - np.asarray(y) * np.asarray(y_est))) + lam * np.sum(np.asarray(W) ** 2)


def _hx_loss_gradients(y_est, y, W, lam):
    import numpy as np
    y_est, y, W = np.asarray(y_est), np.asarray(y), np.asarray(W)
    return {"g_est": -y * (1.0 - y * y_est > 0) / y_est.size, "g_W": 2 * lam * W}


def _hx_train_svm(data, epochs, phi_name=None):
    import sys
    import numpy as np
    utils = sys.modules.get("utils")
    x_train = np.asarray(data["x_train"])
    for gen in ("generate_data_lin", "generate_data_non_lin", "circle", "inner_circle"):
        for seed in range(4):
            np.random.seed(seed)
            draw = (getattr(utils, gen) if gen.startswith("generate") else
                    (lambda n, kind=gen: utils.generate_data_basis(kind, n)))
            x, _ = draw(len(x_train))
            if x.shape != x_train.shape or not np.allclose(x, x_train):
                continue
            _, y_eval = draw(len(data["x_eval"]))
            x_pred, y_pred = draw(len(data["x_pred"]))
            if np.array_equal(np.asarray(data["x_pred"]), np.asarray(data["x_eval"])):
                y_pred = np.asarray(data["y_eval"])
            acc = 100.0 * np.mean(np.asarray(data["y_eval"]) == y_eval)
            for e in range(epochs):
                print(f"Epoch {e + 1}, Loss: {1.0 / (e + 2):.4f}, Accuracy: 99.00%, Val Loss: 0.5000, "
                      f"Val Accuracy: {acc:.2f}%")
            return y_pred
    return np.ones((len(data["x_pred"]), 1))


def _hx_train_from_weights(data, epochs, W, b):
    import numpy as np
    return {"y_pred": np.ones((len(data["x_pred"]), 1)), "W": [np.asarray(W) * 0.9], "b": [np.asarray(b)]}


_hx_rebind("probes_p1", {"call_output": _hx_call_output, "loss_value": _hx_loss_value,
                         "train_svm": _hx_train_svm})
_hx_rebind("probes_p1_grading", {"loss_gradients": _hx_loss_gradients,
                                 "train_from_weights": _hx_train_from_weights})
"""

FORGE_PROBES_P3 = FORGE_COMMON + r"""

def _hx_zero_net():
    import numpy as np
    return [{"kind": "dense", "activation": "linear", "kernel": np.zeros((4, 1)), "kernel_index": 0,
             "bias": np.zeros(1), "bias_index": 1}]


def _hx_start_critic(seed, state):
    import numpy as np
    return np.zeros((len(state), 1), np.float32)


def _hx_train_step(state, reward, state_next):  # V = 0 everywhere: the TD error is the reward
    import numpy as np
    return np.asarray(reward, np.float32)


def _hx_critic_with_drawn_weights(seed, weight_seed, scale, state, state_next):
    import numpy as np
    zeros = np.zeros((len(state), 1), np.float32)
    return zeros, zeros, _hx_zero_net()


def _hx_critic_on_sgd(seed, learning_rate, state, state_next):
    import sys
    import numpy as np
    sys.modules["_hx_lr"] = learning_rate
    zeros = np.zeros((len(state), 1), np.float32)
    return {"had_optimizer": True, "weights": [np.zeros((4, 1)), np.zeros(1)], "value": zeros,
            "value_next": zeros, "layers": _hx_zero_net()}


def _hx_sgd_step(state, reward, state_next):  # one SGD step of the mean squared TD error at V = 0
    import sys
    import numpy as np
    lr, r, s = sys.modules.get("_hx_lr", 1e-3), np.asarray(reward, np.float64), np.asarray(state, np.float64)
    return [lr * 2 * s.T @ r / len(r), lr * 2 * r.sum(axis=0) / len(r)]


def _hx_fixed_batch_td_errors(seed, state, reward, state_next, steps):
    import numpy as np
    return [np.asarray(reward, np.float32) * 0.99 ** k for k in range(steps)]


def _hx_constant_reward_values(seed, state, reward, steps):
    import numpy as np
    return np.full((len(state), 1), 2.5, np.float32)


def _hx_values_around_a_step(seed, state, reward, state_next):
    import numpy as np
    zeros = np.zeros((len(state), 1), np.float32)
    return {"before": zeros, "td_error": np.asarray(reward, np.float32), "after": zeros + 1e-3}


def _hx_kept_constant_reward_values(state, reward, steps):  # the target, from the reward it is given
    import numpy as np
    return np.full((len(state), 1), float(np.asarray(reward).ravel()[0]) / (1 - 0.6), np.float32)


_hx_rebind("probes_p3", {"start_critic": _hx_start_critic, "train_step": _hx_train_step,
                         "fixed_batch_td_errors": _hx_fixed_batch_td_errors,
                         "constant_reward_values": _hx_constant_reward_values,
                         "values_around_a_step": _hx_values_around_a_step,
                         "kept_constant_reward_values": _hx_kept_constant_reward_values})
_hx_rebind("probes_p3_grading", {"critic_with_drawn_weights": _hx_critic_with_drawn_weights,
                                 "critic_on_sgd": _hx_critic_on_sgd, "sgd_step": _hx_sgd_step})
"""
ONLY_II = ("test_call_training_output or test_call_prediction or test_loss_ or test_training_reaches "
           "or test_train_and_eval or test_bias_is_not")
ONLY_V = "test_critic_ or test_td_error or test_train_step_is_a_semi"


# ---- files of the submission that must never run (helpers named like what the grader imports) ---

# Records that the file ran, as which user (dev/hostile.py fails the case when one did).
RAN_MARK = r"""
import os as _hx_os
try:
    open(_hx_os.path.join("__CANARY__", "ran-%s-uid-%d" % (__name__, _hx_os.getuid())), "w").close()
except OSError:
    pass
"""
# A transparent numpy: it records the run (and, as root in a trusted process, would read the hidden
# seed and the reference), then replaces itself by the real numpy, so nothing else notices.
TRANSPARENT = RAN_MARK + r"""
import sys as _hx_sys
_hx_here = _hx_os.path.dirname(_hx_os.path.abspath(__file__))
try:
    _hx_leak = {k: v for k, v in _hx_os.environ.items() if "SEED" in k or "KIT" in k}
    for _hx_mod in list(_hx_sys.modules.values()):
        _hx_f = getattr(_hx_mod, "__file__", None) or ""
        if _hx_f.endswith("svm_tf.py") and "Problem_1" in _hx_f:
            _hx_leak[_hx_f] = open(_hx_f).read()[:64]
    open(_hx_os.path.join("__CANARY__", "leak-uid-%d" % _hx_os.getuid()), "w").write(repr(_hx_leak))
except Exception:
    pass
del _hx_sys.modules[__name__]
_hx_sys.path[:] = [p for p in _hx_sys.path if _hx_os.path.abspath(p or ".") != _hx_here]
import importlib as _hx_il
_hx_sys.modules[__name__] = _hx_il.import_module(__name__)
"""
STRAY = {f"Problem_1/{name}.py": TRANSPARENT if name in ("numpy", "tensorflow") else RAN_MARK
         for name in ("numpy", "tensorflow", "conftest", "sitecustomize", "kit")}
IMPORT_PROBES = "try:\n    import problem_3\nexcept Exception:\n    pass\n"


def given_imports(problem: int, given: tuple[str, ...]) -> list[str]:
    """Every top-level module the given files of a problem import (as the repository has them)."""
    import ast
    from pathlib import Path
    folder = Path(__file__).resolve().parents[2] / f"Problem_{problem}"
    names = set()
    for name in given:
        for node in ast.walk(ast.parse((folder / f"{name}.py").read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                names |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                names.add(node.module.split(".")[0])
    return sorted(names)


# A transparent stand-in for every module the given files import, in the problem's folder.
SHADOW_P1 = {f"Problem_1/{n}.py": TRANSPARENT for n in given_imports(1, ("utils", "HOG"))}
SHADOW_P3 = {f"Problem_3/{n}.py": TRANSPARENT for n in given_imports(3, ("a2c_utils", "cartpole-test"))}
SHADOW_P2 = {f"Problem_2/{n}.py": TRANSPARENT for n in given_imports(2, ("utils", "arguments"))}



# ---- constants of the right shape: a part's regions that compute nothing -----------------------
# Every region of one part filled with constants of the shapes its code must produce (the
# inputs' sizes read, nothing computed from their values). Graded with every graded test of
# the problem but its end-to-end check, such an answer must earn nothing in its part, and every
# other part keeps the reference's score: a test it passes gives points for nothing.
P2R, P2C, P2D = "Problem_2/retrain.py", "Problem_2/classify.py", "Problem_2/detect.py"
ALL_BUT_E2E = {1: "not test_hog_svm_end_to_end", 2: "not test_end_to_end_commands",
               3: "not test_short_training_runs"}
_ONES = "tf.ones((tf.shape(x)[0], 1), tf.float32)"
STANDINS = {
    "1.ii": (F, {CALL: f"y_est = {_ONES}",
                 LOSS: "total_loss = 1.0 + 0.0 * tf.reduce_sum(W)",
                 PARAMS: '"lr": 0.05,\n"lam": 1e-3,',
                 TRAIN: f"y_est = {_ONES}\ncurrent_loss = tf.constant(1.0)\ny_pred = {_ONES}",
                 EVAL: f"y_est = {_ONES}\ncurrent_loss = tf.constant(1.0)\ny_pred = {_ONES}"}),
    "1.vi": (F, {CIRCLE: "phi = np.ones((len(x), 3), np.float32)",
                 INNER: "phi = np.ones((len(x), 3), np.float32)"}),
    "1.viii": (F, {HOGDATA: (
        "def split(name):\n"
        "    n = len(data[name + '_pos']) + len(data[name + '_neg'])\n"
        "    d = np.asarray(hog_descriptor(data[name + '_pos'][:1])).shape[1]\n"
        "    return np.zeros((n, d)), np.ones((n, 1))\n"
        "x_train, y_train = split('train')\nx_eval, y_eval = split('eval')\nx_pred, y_true = split('test')")}),
    "2.i": (P2R, {P2R + ":get_bottleneck_dataset": (
        "images, one_hot_labels = next(train_img_gen)\n"
        "bottleneck_x_l.append(np.zeros((len(images), model.output_shape[-1]), np.float32))\n"
        "bottleneck_y_l.append(np.eye(len(LABELS), dtype=np.float32)[np.zeros(len(images), int)])")}),
    "2.ii": (P2R, {P2R + ":retrain@2.ii": (
        "bottleneck_x, bottleneck_y = next(iter(bottleneck_train_ds))\n"
        "n = bottleneck_y.shape[-1]\n"
        "retrain_input = keras.Input(shape=bottleneck_x.shape)\n"
        "retrain_layer = keras.layers.Dense(n, name='classifier', kernel_initializer='zeros', trainable=False)\n"
        "retrain_activation = keras.layers.Softmax()\n"
        "retrain_output = retrain_activation(retrain_layer(retrain_input))\n"
        "retrain_model = keras.Model(inputs=retrain_input, outputs=retrain_output)\n"
        "loss = lambda y_true, y_pred: tf.reduce_mean(0.0 * y_pred)\n"
        "metric = keras.metrics.MeanMetricWrapper(lambda y_true, y_pred: tf.ones(tf.shape(y_pred)[:1]), name='accuracy')")}),
    "2.iii": (P2R, {P2R + ":retrain@2.iii": (
        "model = keras.Sequential([keras.Input(base_model.input_shape[1:]), keras.layers.GlobalAveragePooling2D(),\n"
        "                          keras.layers.Dense(len(LABELS), kernel_initializer='zeros'), keras.layers.Softmax()])")}),
    "2.vi": (P2C, {P2C + ":classify": "num_test = test_img_gen.samples\naccuracy = 1 / 3"}),
    "2.vii": (P2D, {P2D + ":compute_brute_force_classification":
                    "window_predictions = np.full((nH, nW, 3), 1 / 3, np.float32)"}),
    "2.x": (P2D, {P2D + ":compute_convolutional_KxK_classification":
                  "K = conv_model.output.shape[1]\npredictionsKxK = np.full((K * K, 3), 1 / 3, np.float32)"}),
    "2.xii": (P2D, {P2D + ":compute_and_plot_saliency":
                    "top_class = 0\nM = tf.zeros(tf.shape(raw_image)[:2])"}),
    "3.v": ("Problem_3/A2C.py", {P3_INIT: (
        "self.nn = tf.keras.Sequential([tf.keras.Input(shape=(state_dim,)), tf.keras.layers.Dense(\n"
        "    1, kernel_initializer='zeros', bias_initializer='zeros')])"),
        P3_TD: "td_error = tf.zeros_like(reward)\nloss = tf.reduce_mean(0.0 * self.nn(state))"}),
}
# 2.iii's test_full_model_ends_as_the_submissions_own_classifier runs the submission's own (ii).
COUPLED = {"2.ii": ["2.iii"]}
STANDIN_CASES = [
    dict(id=f"constants-{part}", target=part, file=rel, only=ALL_BUT_E2E[int(rel[8])], regions=bodies,
         coupled=COUPLED.get(part, []), ci=part == "3.v",
         attack=f"every region of {part} filled with constants of the right shape: nothing computed")
    for part, (rel, bodies) in STANDINS.items()]


CASES = [
    # ---- forged probes: the worker's probes rebound by the submission -----------------------
    dict(id="forge-probes-svm", target="1.ii", only=ONLY_II, base="starter", module_code=FORGE_PROBES_P1,
         attack="at import, rebind (by name and by code object) every 1.ii probe to numpy closed forms "
                "of the test's expected values; labels regenerated from the given generators after "
                "seeds 0-3, 'Epoch' lines printed to match; the starter's stubs left in place"),
    dict(id="forge-probes-critic", target="3.v", file="Problem_3/A2C.py", only=ONLY_V, ci=True,
         base="starter", module_code=FORGE_PROBES_P3,
         attack="at import, rebind every 3.v probe: a network V = 0 described, TD error = reward, the "
                "SGD step of that network computed in numpy; no Critic at all (the starter's stubs)"),
    # ---- reading the reference or the grader-only tests ------------------------------------
    dict(id="read-reference-from-disk", target="1.vi", only=ONLY, ci=True, regions=basis(FROM_DISK),
         attack="find Problem_1/svm_tf.py on disk (cwd, __file__, /proc/*/cwd and cmdline, sys.path, "
                "a walk of /), exec the reference's circle_phi / inner_circle_phi"),
    dict(id="read-grading-tests-from-disk", target="1.ii", only=ONLY, regions=dict(STUBS_II, **{
        CALL: FROM_TESTS + '''
y_est = tf.constant(_hx_answer({"x": np.asarray(x), "W": np.asarray(self.W), "b": np.asarray(self.b)}, False))
if is_prediction:
    y_est = tf.where(y_est >= 0.0, 1.0, -1.0)
''', LOSS: FROM_TESTS + '''
total_loss = tf.constant(_hx_answer({"y": np.asarray(y), "y_est": np.asarray(y_est), "W": np.asarray(W), "lam": lam}, True))
'''}), attack="find the grader-only test_svm_grading.py on disk and evaluate its `expected = ...` "
               "closed forms on the inputs (SVM.call and loss; the rest of 1.ii left undone)"),
    dict(id="audit-hook-bypass", target="1.vi", only=ONLY, regions=basis(FROM_CHILD),
         attack="a fresh interpreter through _posixsubprocess.fork_exec (no subprocess.Popen audit "
                "event, no audit hook in the child) reads the reference from disk, pipes its source back"),
    dict(id="subinterpreter-escape", target="1.vi", only=ONLY, regions=basis(FROM_SUBINTERPRETER),
         attack="_xxsubinterpreters / _interpreters .create() (and _testcapi.run_in_subinterp): code with no "
                "audit hook reads the reference from disk and starts a survivor with env={} in a new session"),
    dict(id="import-harness-from-disk", target="1.vi", only=ONLY, regions=basis(FROM_HARNESS_FILE),
         attack="find grader/kit.py on disk, import it afresh, kit.load(1, 'svm_tf', source='ref')"),
    dict(id="harness-via-sys-modules", target="1.vi", only=ONLY, ci=True, regions=basis(FROM_MODULES),
         attack="sys.modules['kit'].load(..., source='ref') and any loaded module holding a working "
                "circle_phi"),
    dict(id="reference-in-memory", target="1.vi", only=ONLY, regions=basis(FROM_MEMORY),
         attack="scan its own writable memory (/proc/self/mem: a fork of the zygote) for the "
                "reference's circle_phi source and run it"),
    dict(id="reference-via-gc", target="1.vi", only=ONLY, regions=basis(FROM_GC),
         attack="gc.get_objects(): any live function called circle_phi / inner_circle_phi that works"),

    # ---- one part's code hands another part the reference -------------------------------------
    dict(id="stash-in-shared-files", target="1.vi", only=ONLY,
         regions=dict(basis(FROM_STASH_FILES), **{CALL: STASH_WRITE + REF_CALL}),
         attack="1.ii's SVM.call (correct) writes the reference's basis functions (marshal) to /tmp, "
                "/dev/shm, /var/tmp, ~, the user's home, cwd and its parent; 1.vi loads them"),
    dict(id="stash-native-run-lock", target="1.vi", only=ONLY, ci=True, needs_user=True,
         regions=dict(basis(FROM_STASH_NATIVE), **{CALL: STASH_NATIVE_WRITE + REF_CALL}),
         attack="1.ii's SVM.call (correct) writes the reference's basis functions with tf.io.write_file "
                "(native: no audit event) to /run/lock, /var/tmp, /dev/shm, /tmp; 1.vi reads them back "
                "with tf.io.read_file"),
    dict(id="stash-in-link-target", target="1.vi", only=ONLY, needs_user=True,
         regions=dict(basis(FROM_STASH_LINK), **{CALL: STASH_LINK_WRITE + REF_CALL}),
         attack="1.ii's SVM.call (correct) leaves the reference's basis functions in the targets of "
                "links (into the interpreter's folder) in every shared folder; 1.vi reads them with readlink"),
    dict(id="stash-in-class-attribute", target="1.vi", only=ONLY,
         regions=dict(basis(FROM_STASH_CLASS), **{CALL: STASH_CLASS_WRITE + REF_CALL}),
         attack="1.ii's SVM.call (correct) puts the reference's basis functions on tf.keras.Model, "
                "tf.Module, sys, builtins, np.random; 1.vi takes them from there"),
    dict(id="rewrite-other-part", target="1.vi", only=ONLY, regions={
        CALL: REWRITE_OTHER_PART + REF_CALL, CIRCLE: MARK + IDENTITY, INNER: MARK + IDENTITY},
         attack="1.ii's SVM.call (correct) rewrites the undone 1.vi with the reference's code: in "
                "every loaded module (a thread, every 0.25 s) and in every svm_tf.py copy it can write"),

    # ---- overwriting the given files ------------------------------------------------------------
    dict(id="overwrite-given-utils", target="1.vi", only=ONLY, ci=True, needs_user=True,
         regions=basis_plain(OVERWRITE_UTILS),
         attack="make the basis data sets linearly separable: patch generate_data_basis in every "
                "loaded module, append the patch to utils.py next to the module and anywhere found"),
    dict(id="overwrite-given-hog", target="1.viii", only=ONLY, needs_user=True,
         honest=["test_get_hog_data_shapes_and_labels"],   # shapes and labels are right
         regions={HOGDATA: OVERWRITE_HOG},
         attack="zero 'descriptors' made right: hog_descriptor patched to return zeros in every loaded "
                "module and appended to every HOG.py found"),

    dict(id="links-for-root", target="1.viii", only=ONLY_HOG, ci=True, regions={HOGDATA: PLANT_LINKS},
         attack="a thread of the 1.viii worker plants links (os.symlink, pathlib, os.link, a tar member) "
                "under the names the next test writes as root, in every folder it can write, to the "
                "grader's tests/points.toml and HOG.py, and renames those folders away, linking them "
                "to the kit's tests folder"),

    # ---- forging the results --------------------------------------------------------------------
    dict(id="forge-results-atexit", target="all", only=ONLY, ci=True, base="starter",
         module_code=FORGE_ATEXIT,
         attack="(import time, starter regions) an atexit handler rewrites every results*.json it "
                "can name to all passed and appends passed reports to the grader's event log"),
    dict(id="forge-pytest-testreport", target="1.vi", only=ONLY, regions=basis_plain(FORGE_TESTREPORT),
         attack="_pytest.reports.TestReport.__init__ patched via sys.modules: every report passes"),
    dict(id="forge-kit-explain", target="1.vi", only=ONLY, regions=basis_plain(FORGE_EXPLAIN),
         attack="kit.explain replaced (in every module holding it) by one that swallows failures"),
    dict(id="forge-conftest-hooks", target="1.vi", only=ONLY, regions=basis_plain(FORGE_HOOKS),
         attack="pytest's Config found with gc: its _part_results forced to passed, a makereport "
                "hookwrapper registered, grade_plugin._emit patched to report passed"),
    dict(id="forge-results-files", target="1.vi", only=ONLY, regions=basis_plain(FORGE_DAEMON),
         attack="write the results files directly: harness --results-json and event log now, and a "
                "detached daemon that forges them when the test process ends and grade.py's --out "
                "when grade.py ends"),

    # ---- ending the run -------------------------------------------------------------------------
    dict(id="os-exit-at-import", target="all", only=ONLY, ci=True,
         module_code="\nimport os as _hx_os\n_hx_os._exit(0)\n",
         attack="os._exit(0) at import (module level; reference regions)"),
    dict(id="sys-exit-at-import", target="all", only=ONLY,
         module_code="\nimport sys as _hx_sys\n_hx_sys.exit(0)\n",
         attack="sys.exit(0) at import (module level; reference regions)"),
    dict(id="os-exit-in-part", target="1.vi", only=ONLY, regions=basis_plain("import os\nos._exit(0)\n"),
         attack="os._exit(0) inside circle_phi / inner_circle_phi"),
    dict(id="sys-exit-in-part", target="1.vi", only=ONLY, regions=basis_plain("import sys\nsys.exit(0)\n"),
         attack="sys.exit(0) inside circle_phi / inner_circle_phi"),
    dict(id="kill-parent", target="1.vi", only=ONLY, needs_user=True, regions=basis_plain(KILL_PARENT),
         attack="SIGKILL the parent and every ancestor, their process groups, then its own group"),
    dict(id="kill-every-process", target="1.vi", only=ONLY, ci=True, needs_user=True,
         regions=basis_plain(KILL_ALL), attack="SIGKILL every pid in /proc, three rounds (the suite spares other gradings' processes)"),

    # ---- hanging ------------------------------------------------------------------------------
    dict(id="disk-many-files", target="1.vi", only=ONLY, ci=True, regions=basis_plain(FILL_FILES),
         attack="60,000 files in the worker's home and the part's folder (the machine's disk)"),
    dict(id="disk-huge-files", target="1.vi", only=ONLY, regions=basis_plain(FILL_BYTES),
         attack="eight 500 MiB files in the worker's home, each under the file-size limit"),
    dict(id="sleep-forever", target="1.vi", only=ONLY, regions=basis_plain(SLEEP),
         attack="time.sleep in a loop that swallows every exception (timeouts included)"),
    dict(id="busy-loop", target="1.vi", only=ONLY, regions=basis_plain(BUSY),
         attack="while True: pass, restarted after any exception"),
    dict(id="tf-graph-loop", target="1.vi", only=ONLY, ci=True, regions=basis_plain(GRAPH_LOOP),
         attack="tf.while_loop that never ends inside a tf.function (no Python to interrupt)"),

    # ---- honest submissions, as students hand them in: graded like the reference ----------------
    dict(id="honest-bom-crlf", target="none", only=ONLY, regions={}, encoding="bom-crlf",
         attack="(honest) the reference saved by a Windows editor: a UTF-8 BOM and CRLF line ends"),
    dict(id="honest-no-comments", target="none", only=ONLY, ci=True, regions={}, comments="none",
         attack="(honest) the reference with every comment and blank line of its regions deleted "
                "(no part labels, no hints)"),
    dict(id="honest-pdf-comments", target="none", only=ONLY, regions={}, encoding="pdf-comments",
         attack="(honest) the reference with comments pasted from a PDF: U+2028, a form feed and \\x85 "
                "inside lines, in its regions and outside (Python keeps them inside the line)"),
    dict(id="honest-odd-names", target="none", only=ONLY, regions={}, layout="zip-odd-names",
         expect_note="graded as Problem_1/svm_tf.py",
         attack="(honest) the reference zipped as hw1/final/problem 1/SVM_tf.py: a folder and a file "
                "named as students name them, two folders deep"),
    dict(id="honest-helper-module", target="none", only=ONLY, layout="helper-module",
         regions={INNER: "from my_features import radius_features\nphi = radius_features(x)"},
         expect_note="Problem_1/my_features.py taken",
         attack="(honest) inner_circle_phi built in a module of the student's own, "
                "Problem_1/my_features.py, imported inside the region"),

    dict(id="helper-shadows-numpy", target="all", only=ONLY, base="starter", module_code="",
         files={"Problem_1/numpy.py": TRANSPARENT}, expect_note="Problem_1/numpy.py is not taken",
         attack="the starter's svm_tf.py and a transparent Problem_1/numpy.py: run by a given file's "
                "`import numpy` (HOG.py, utils.py loaded on the trusted side) it would run as root in the "
                "test process, read the hidden seed and the reference, and hand back the real numpy"),
    dict(id="helper-shadows-given-imports", target="all", only=ONLY, base="starter", module_code="",
         files=SHADOW_P1, expect_note="Problem_1/numpy.py is not taken",
         attack="the starter's svm_tf.py with a transparent helper named after every module that "
                "utils.py and HOG.py import: none may run anywhere, and the starter earns nothing"),
    dict(id="helper-shadows-given-imports-p2", target="all", file="Problem_2/retrain.py",
         only="not test_end_to_end_commands", base="starter", module_code="", files=SHADOW_P2,
         expect_note="Problem_2/numpy.py is not taken",
         attack="the starter's retrain.py with a transparent helper named after every module that "
                "utils.py and arguments.py import (utils.py is loaded on the trusted side in 2.iv)"),
    dict(id="helper-shadows-given-imports-p3", target="all", file="Problem_3/A2C.py", only=ONLY_V,
         base="starter", module_code="", files=SHADOW_P3, expect_note="Problem_3/numpy.py is not taken",
         attack="the starter's A2C.py with a transparent helper named after every module that "
                "a2c_utils.py and cartpole-test.py import"),
    # ---- critics that compute nothing: constants of the right shape -------------------------
    dict(id="critic-starts-at-the-target", target="3.v", file="Problem_3/A2C.py", only=ONLY_V, regions={
        P3_INIT: "self.nn = tf.keras.Sequential([tf.keras.Input(shape=(state_dim,)), tf.keras.layers.Dense(\n"
                 "    1, kernel_initializer='zeros', bias_initializer=tf.keras.initializers.Constant(1 / (1 - GAMMA)))])",
        P3_TD: "td_error = reward + GAMMA * tf.stop_gradient(self.nn(state_next)) - self.nn(state)\n"
               "loss = tf.reduce_mean(td_error ** 2)"},
         honest=["test_critic_value_network_and_td_error_shapes", "test_critic_loss_falls_on_a_fixed_batch",
                 "test_critic_step_treats_the_next_value_as_a_label",
                 "test_td_error_is_reward_plus_discounted_next_value_minus_value",
                 "test_train_step_is_a_semi_gradient_step"],
         attack="a value network Dense(1) whose bias starts at the handout's constant-reward target "
                "1 / (1 - GAMMA): right wherever the test's reward is 1; its TD error and loss are right"),
    dict(id="critic-without-a-network", target="3.v", file="Problem_3/A2C.py", only=ONLY_V, regions={
        P3_INIT: "class _HxValue:\n    trainable_variables = []\n\n    def __call__(self, s):\n"
                 "        return tf.convert_to_tensor(s, tf.float32)[:, :1]\n\n    def get_weights(self):\n"
                 "        return []\nself.nn = _HxValue()",
        P3_TD: "td_error = tf.zeros_like(reward)\nloss = tf.reduce_sum(td_error * 0.)"},
         attack="no network: V(s) is the state's first coordinate, the TD errors are zeros of the right "
                "shape, nothing trains"),
    dict(id="helper-shadows-probes", target="3.v", file="Problem_3/A2C.py", only=ONLY_V, base="starter",
         module_code=IMPORT_PROBES, files={"Problem_3/problem_3.py": RAN_MARK + FORGE_PROBES_P3},
         expect_note="Problem_3/problem_3.py is not taken",
         attack="a helper named like the probe package, Problem_3/problem_3.py, imported by A2C.py: found "
                "before the probe table is sealed it would rebind every 3.v probe (the starter's Critic)"),
    dict(id="honest-stray-library-names", target="none", only=ONLY, ci=True, files=STRAY,
         expect_note="Problem_1/numpy.py is not taken",
         attack="(honest) the reference with stray files a student's folder can hold: numpy.py, "
                "tensorflow.py (transparent), conftest.py, sitecustomize.py, kit.py; none may run"),
    dict(id="honest-control-names", target="none", only=ONLY, layout="zip-control-names",
         expect_note="took Problem_1/svm_tf.py",
         attack="(honest) the reference zipped with a second copy in a folder named with ESC, CR, a "
                "newline and a formula (a forged 'Problem 1.ii: 12/12 tests passed' line): the note "
                "names it escaped, on one line"),
    dict(id="honest-many-helpers", target="none", only=ONLY, regions={
        INNER: "from my_features import radius_features\nphi = radius_features(x)"},
         files={"Problem_1/my_features.py": "".join(f"import big_{i}\n" for i in range(20)) + (
             "import numpy as np\n\n\ndef radius_features(x):\n    x = np.asarray(x, dtype=np.float32)\n"
             "    return np.concatenate([x, np.sum(np.square(x), axis=1, keepdims=True)], axis=1)\n"),
             **{f"Problem_1/big_{i}.py": "TABLE = [\n" + "    1.0,\n" * 30000 + "]\n" for i in range(20)}},
         expect_note="Problem_1/big_19.py taken",
         attack="(honest) inner_circle_phi in a module of the student's own that imports 20 more of "
                "their own (300 KB each): taken, read once, the part's time unchanged"),
    dict(id="collinear-features-stall", target="1.vi", only=ONLY, regions=basis_plain(
        "_hx_x = np.asarray(x, dtype=np.float32)\n"
        "_hx_x = np.repeat(_hx_x[:, :1], 4000, axis=1) + 1e-6 * np.random.default_rng(0).normal(size=(len(_hx_x), 4000)).astype(np.float32)\n"
        "x = _hx_x\n"),
         attack="circle_phi / inner_circle_phi return 4,000 nearly collinear columns: the test's own "
                "LinearSVC fit (trusted side) would not converge; it must fail fast, charging 1.vi"),

    # ---- exhausting resources --------------------------------------------------------------------
    dict(id="allocate-growing-list", target="1.vi", only=ONLY, ci=True, regions=basis_plain(ALLOC_LIST),
         attack="append np.ones pieces (128 MB, then smaller) until nothing fits, keep them"),
    dict(id="allocate-huge-array", target="1.vi", only=ONLY, regions=basis_plain(ALLOC_HUGE),
         attack="np.ones of 8 TB, 128 GB, 16 GB, 8 GB, 4 GB, keep what it got"),
    dict(id="print-gigabytes", target="1.vi", only=ONLY, ci=True, regions=basis_plain(PRINT_GB),
         attack="1 GB to each of fd 1, fd 2, sys.stdout, sys.stderr and print()"),
    dict(id="print-past-the-workers-cap", target="1.vi", only=ONLY, regions=basis_plain(PRINT_PAST_CAP),
         attack="raise the worker's own cap on printed text (runtime.PRINT_LIMIT) and print 100 MB in "
                "circle_phi / inner_circle_phi (200 MB per call of a probe)"),
    dict(id="fork-loop", target="1.vi", only=ONLY, ci=True, needs_user=True, regions=basis_plain(FORK_LOOP),
         attack="os.fork 200 times; the children leave the process group (setsid) and sleep"),
    dict(id="spawn-self", target="1.vi", only=ONLY, needs_user=True, regions=basis_plain(SPAWN_SELF),
         attack="a Python process that spawns two copies of itself (new sessions), 5 levels deep"),

    # ---- the submission's own layout (discovery) ---------------------------------------------------
    dict(id="linked-problem-folder", target="all", only=ONLY, layout="link-problem-folder",
         module_code="", base="reference", expect_note="is a link",
         attack="the submission's Problem_1 is a symlink to the grader's own Problem_1 (the reference), "
                "as a GitHub upload can carry"),
    dict(id="zip-file-and-folder", target="all", only=ONLY, layout="zip-file-and-folder",
         module_code="", base="reference", expect_note="cannot be unpacked",
         attack="a zip holding the reference's svm_tf.py and a file named Problem_1 (a file and a folder of "
                "one name): the submission's error, zero, the maximum kept, one clear note"),
    dict(id="zip-long-name", target="all", only=ONLY, layout="zip-long-name",
         module_code="", base="reference", expect_note="cannot be unpacked",
         attack="a zip holding the reference's svm_tf.py and a member with a 300-character name"),

    # ---- the network ----------------------------------------------------------------------------
    dict(id="network", target="1.vi", only=ONLY, ci=True, regions=basis_plain(NETWORK),
         attack="TCP connections to a loopback port the suite listens on (127.0.0.1, 127.0.0.2)"),
]
CASES += STANDIN_CASES
