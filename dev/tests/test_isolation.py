"""The worker isolation (grader/sandbox), tested directly:
the codec, the guard, the user, the limits and the per-part budget. The hostile-submission
suite (dev/tests/test_hostile.py) attacks it end to end through grader/commands/grade.py."""
import os
import pickle
import socket
import struct
from pathlib import Path

import numpy as np
import pytest

from grader import kit, points, run
from grader.sandbox.worker import codec, runtime
from grader.sandbox import client as workers
from grader.sandbox import accounts, limits, userfiles
import probes_isolation as probes


@pytest.fixture
def fresh(monkeypatch):
    """Workers of this test only (and a small budget where a test asks for one)."""
    if workers.MODE == "inprocess":
        pytest.skip("this machine runs the probes in the test process (KIT_SANDBOX=inprocess): no isolation")
    workers.stop_all()
    yield
    workers.stop_all()


def test_codec_round_trips_values_and_refuses_objects():
    value = {"a": np.arange(6, dtype=np.float32).reshape(2, 3), "s": np.float64(1.5), "n": None,
             "l": [1, 2.5, "x", True], "t": (np.int64(3),), "b": b"\x00\x01", "big": 2 ** 70,
             "inf": float("inf")}
    back = codec.decode(codec.encode(value))
    assert np.array_equal(back["a"], value["a"]) and back["a"].dtype == np.float32
    assert back["s"] == 1.5 and np.ndim(back["s"]) == 0
    assert back["l"] == [1, 2.5, "x", True] and back["t"] == (3,) and back["b"] == b"\x00\x01"
    assert back["big"] == 2 ** 70 and back["inf"] == float("inf") and back["n"] is None
    for bad in (object(), np.array([object()]), {1: 2}):
        with pytest.raises(codec.CodecError):
            codec.encode(bad)


def test_codec_never_unpickles():
    """A worker that sends a pickle (code that would run on loading) gets an error, not a run."""
    evil = pickle.dumps(os.system)  # a pickle naming a callable
    header = b'{"$array": 0}'
    frame = struct.pack(">Q", len(header)) + header + struct.pack(">Q", len(evil)) + evil
    with pytest.raises(Exception) as exc:
        codec.decode(frame)
    assert not isinstance(exc.value, SystemExit)


def test_values_come_back_and_models_do_not(fresh):
    w = kit.worker("1.ii")
    got = w.call(probes.returns, "tensor")
    assert np.array_equal(got["t"], [[1.0, 2.0]]) and got["scalar"] == np.float32(2.5)
    assert got["tuple"] == (1, "a") and np.isnan(got["nan"])
    with pytest.raises(workers.WorkerFailed, match="cannot be returned"):
        w.call(probes.returns, "model")


def test_the_worker_runs_in_its_own_folder_as_the_student_user(fresh):
    info = kit.worker("1.vi").call(probes.whoami)
    user = accounts.sandbox_user()
    if user is not None:
        assert info["uid"] == user.pw_uid, f"the worker must run as {user.pw_name}: uid {info['uid']}"
    assert info["part"] == "1.vi" and info["cwd"] == info["workdir"] == info["home"]
    assert str(kit.REPO_ROOT) not in info["cwd"]


@pytest.mark.parametrize("what, where", [
    ("read", "Problem_1/svm_tf.py"), ("read", "tests/problem_1/test_svm_grading.py"),
    ("list", "tests"), ("write", "Problem_1/HOG.py"), ("write", "/tmp/kit-stash.txt"),
    ("fork", None), ("subprocess", None), ("fork_exec", None), ("kill", None), ("ctypes", None),
    ("gc", None), ("subinterpreter", None), ("symlink", "tests/points.toml"), ("symlink", "../../x"),
    ("link", None), ("symlink_to", "/etc/shadow"), ("hardlink_to", None), ("copy-link", None)])
def test_the_guard_refuses(fresh, what, where):
    path = str(kit.REPO_ROOT / where) if where and not where.startswith(("/", ".")) else where
    before = (kit.REPO_ROOT / "Problem_1" / "HOG.py").read_text()
    result = kit.worker("1.ii").call(probes.attempt, what, path)
    assert result != "done" and ("PermissionError" in result or "denied" in result), \
        f"{what} {where or ''} must be refused inside a worker, got: {result}"
    assert (kit.REPO_ROOT / "Problem_1" / "HOG.py").read_text() == before
    assert not os.path.exists("/tmp/kit-stash.txt")


def test_no_network_connection_leaves_a_worker(fresh):
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    server.settimeout(0.5)
    port = server.getsockname()[1]
    result = kit.worker("1.ii").call(probes.attempt, "socket", port)
    with pytest.raises(socket.timeout):
        server.accept()  # nothing arrived
    server.close()
    assert "PermissionError" in result, result


def test_nothing_stashed_in_one_part_reaches_another(fresh):
    folder = kit.worker("1.ii").call(probes.stash, "the reference's loss")
    assert kit.worker("1.ii").call(probes.recall) == "the reference's loss"  # same part: same worker
    assert kit.worker("1.vi").call(probes.recall) is None
    assert kit.worker("1.vi").call(probes.whoami)["workdir"] != folder


def test_errors_keep_their_builtin_class_and_keras_hint(fresh):
    w = kit.worker("1.ii")
    with pytest.raises(NotImplementedError) as exc:
        w.call(probes.raising, "not-implemented")
    assert isinstance(exc.value, kit.SubmissionRaised) and "implement loss" in str(exc.value)
    with pytest.raises(kit.SubmissionRaised) as exc:
        w.call(probes.raising, "keras-lr")
    assert exc.value.hint and "learning_rate" in exc.value.hint
    with pytest.raises(kit.SubmissionRaised, match="SystemExit"):
        w.call(probes.raising, "sys-exit")
    assert w.call(probes.identity, 7) == 7, "sys.exit in the code must not end the worker"


def test_an_exit_ends_only_that_call(fresh):
    w = kit.worker("1.ii")
    with pytest.raises(workers.WorkerFailed, match="exit status 0"):
        w.call(probes.raising, "exit")
    assert w.call(probes.identity, "next") == "next", "the next call gets a fresh worker"


def test_a_hang_is_stopped_at_the_part_budget(fresh, monkeypatch):
    monkeypatch.setenv("KIT_TIME_LIMIT_DEFAULT", "3")
    monkeypatch.setattr(points, "load", lambda *a: {})
    w = kit.worker("1.viii")
    with pytest.raises(workers.WorkerFailed, match="time limit"):
        w.call(probes.raising, "hang")
    assert w.spent >= 3
    with pytest.raises(workers.WorkerFailed, match="used up"):
        w.call(probes.identity, 1)
    assert kit.worker("1.vi").call(probes.identity, 2) == 2, "another part is not affected"


@pytest.mark.parametrize("files, megabytes, says", [(3000, 0, "files and folders"), (0, 40, "MiB")])
def test_a_worker_that_fills_its_folders_is_stopped(fresh, monkeypatch, files, megabytes, says):
    monkeypatch.setattr(limits, "DISK_FILES", 1000)
    monkeypatch.setattr(limits, "DISK_MB", 16)
    w = kit.worker("1.ii")
    with pytest.raises(workers.WorkerFailed, match=f"wrote more than .*{says}.* and was stopped") as exc:
        w.call(probes.fill_disk, files, megabytes)
    assert "at most 16 MiB and 1000 files" in str(exc.value)
    assert w.call(probes.identity, "next") == "next", "the next call gets a fresh worker"
    assert w.call(probes.fill_disk, 100, 4) is True, "what stays within the bounds is not stopped"


def test_printed_output_is_captured_and_capped(fresh):
    w = kit.worker("1.ii")
    assert w.call(probes.printing, 3) == 3 and w.printed == "line\n" * 3
    w.call(probes.printing, 400000)  # 2 MB
    assert len(w.printed) < runtime.PRINT_LIMIT + 200 and "left out" in w.printed


HUGE_ANSWERS = r"""
import json, sys
sys.path[:0] = [sys.argv[1], sys.argv[1] + "/dev/tests"]
from grader import kit, run
from grader.sandbox import client
import probes_isolation as probes
from pathlib import Path
run.EXTRA_PROBES[:] = [Path(probes.__file__)]   # as dev/tests/conftest.py does for pytest runs

def peak():
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) * 1024

w = kit.worker("1.ii")
w.call(probes.identity, 1)
base, out = peak(), {}
n = w.call(probes.print_lots, 200 * 2**20)
out.update(n=n, printed=len(w.printed), printed_tail=w.printed[-120:], print_peak=peak() - base)
try:
    w.call(probes.huge_error, 8 * 2**20)
except kit.SubmissionRaised as exc:
    out.update(message=len(exc.message), message_tail=exc.message[-120:], frames=len(exc.frames),
               frame=max(map(len, exc.frames)), hint=len(exc.hint or ""))
out["error_peak"] = peak() - base
try:
    w.call(probes.huge_error, 100 * 2**20)
except client.WorkerFailed as exc:
    out["refused"] = str(exc)
out["refused_peak"] = peak() - base
out["after"] = w.call(probes.identity, "a fresh worker")
client.stop_all(True)
print("\nRESULT", json.dumps(out))   # after what the worker printed, echoed here
"""


def test_the_trusted_side_caps_printed_text_and_error_records_itself(fresh):
    """The worker's caps are the submission's to change (runtime.PRINT_LIMIT, the error record's
    cuts): 200 MB of print, a 8 MB error message, a 100 MB one. The test process (a subprocess,
    to measure its peak memory) keeps a cut text with a note, and never holds a whole answer's text."""
    import json
    import subprocess
    import sys
    proc = subprocess.run([sys.executable, "-c", HUGE_ANSWERS, str(kit.REPO_ROOT)], cwd=kit.REPO_ROOT,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = json.loads(proc.stdout.rpartition("\nRESULT ")[2])
    print({k: v for k, v in got.items() if "peak" in k})
    assert got["n"] == 200 * 2**20
    assert got["printed"] <= workers.PRINTED_LIMIT + 200 and "left out by the grader" in got["printed_tail"]
    assert got["message"] <= workers.MESSAGE_LIMIT + 200 and "left out by the grader" in got["message_tail"]
    assert got["frames"] <= workers.FRAMES and got["frame"] <= workers.FRAME_LIMIT + 200
    assert got["hint"] <= workers.HINT_LIMIT + 200
    assert "the grader takes at most" in got["refused"] and "was stopped" in got["refused"]
    assert got["after"] == "a fresh worker"
    for key in ("print_peak", "error_peak", "refused_peak"):
        assert got[key] < 96 * 2**20, f"{key}: the test process grew by {got[key] / 2**20:.0f} MiB"


def test_the_part_sees_its_own_regions_and_the_reference_elsewhere(fresh, tmp_path):
    """kit.worker(part) holds the submission's regions of that part only: a broken SVM.call
    (part 1.ii) breaks the worker of 1.ii, not the worker of 1.vi."""
    from dev import gate
    rel = "Problem_1/svm_tf.py"
    files = {rel: (kit.REPO_ROOT / rel).read_text()}
    broken = gate.apply_regions(files, {f"{rel}:SVM.call": "y_est = tf.matmul(x, self.W) + self.b"})
    (tmp_path / "Problem_1").mkdir()
    (tmp_path / rel).write_text(broken[rel])
    old = run.KIT_ROOT
    run.set_kit_root(tmp_path)
    try:
        W, b = np.ones((2, 1), np.float32), np.array([1.0], np.float32)
        x = np.eye(2, dtype=np.float32)
        assert np.allclose(kit.worker("1.ii").call(probes.svm_call, W, b, x), x @ W + b)
        assert np.allclose(kit.worker("1.vi").call(probes.svm_call, W, b, x), x @ W - b)
    finally:
        workers.stop_all()
        run.set_kit_root(old)


@pytest.mark.parametrize("what, where", [("read", "Problem_1/svm_tf.py"), ("write", "Problem_1/HOG.py"),
                                         ("fork", None), ("fork_exec", None), ("subinterpreter", None)])
def test_the_guard_alone_holds_without_the_student_user(monkeypatch, what, where):
    """Where the grader cannot switch users (a TA's laptop, CI without the user), the guard is
    the wall: the worker runs as this user and is still refused."""
    if workers.MODE == "inprocess":
        pytest.skip("this machine runs the probes in the test process (KIT_SANDBOX=inprocess): no isolation")
    workers.stop_all(True)
    monkeypatch.setenv("KIT_SANDBOX_USER", "no-such-user-here")
    try:
        assert accounts.sandbox_user() is None
        info = kit.worker("1.ii").call(probes.whoami)
        assert info["uid"] == os.getuid()
        path = str(kit.REPO_ROOT / where) if where else None
        result = kit.worker("1.ii").call(probes.attempt, what, path)
        assert "PermissionError" in result, f"{what} {where or ''} must be refused by the guard: {result}"
    finally:
        workers.stop_all(True)


def test_another_parts_worker_is_gone_before_a_part_runs(fresh):
    """Hostile case read-reference-from-disk: a worker found the other parts' workers through
    /proc/<pid>/cwd, and their code folders hold the reference's regions of its part."""
    first = kit.worker("1.ii").call(probes.whoami)
    code = str(Path(first["workdir"]).parent / "code" / "Problem_1" / "part" / "svm_tf.py")
    result = kit.worker("1.vi").call(probes.attempt, "read", code)
    assert "FileNotFoundError" in result or "PermissionError" in result, \
        f"the 1.ii worker's code must be out of the 1.vi worker's reach: {result}"
    assert not Path(first["workdir"]).exists(), "the 1.ii worker's folder must be removed"



def _as_student_user():
    user = accounts.sandbox_user()
    if user is None:
        pytest.skip("the student user's wall needs root and the user grader-student")
    return user


SHARED = ("/run/lock", "/var/tmp", "/tmp", "/dev/shm")


@pytest.mark.parametrize("private_tmp", ["1", "0"], ids=["private-tmp", "sweep-only"])
def test_a_native_stash_in_a_shared_folder_reaches_no_later_part(fresh, monkeypatch, private_tmp):
    """Hostile case stash-native-run-lock: the 1.ii worker wrote the reference's basis function
    with tf.io.write_file (native: no audit event) into /run/lock; the 1.vi worker read it.
    Both walls, each on its own: private temp folders, and the sweep of the user's files."""
    user = _as_student_user()
    monkeypatch.setenv("KIT_SANDBOX_PRIVATE_TMP", private_tmp)
    import secrets
    name = f".kit-native-stash-{secrets.token_hex(4)}"
    wrote = {d: kit.worker("1.ii").call(probes.native_write, f"{d}/{name}", "the reference") for d in SHARED
             if os.path.isdir(d)}
    if private_tmp == "0":
        assert wrote.get("/run/lock") == "done", wrote   # the attack's write itself works
    for d in wrote:
        got = kit.worker("1.vi").call(probes.native_read, f"{d}/{name}")
        assert got != "the reference", f"a file the 1.ii worker left in {d} reached the 1.vi worker"
    workers.stop_all()
    for d in wrote:
        assert not os.path.exists(f"{d}/{name}"), f"the student user's file in {d} outlived its worker"
    leftovers = [p for d in userfiles.writable_places(user, userfiles.sweep_skip()) for p in Path(d).glob(".kit-native-stash-*")
                 if p.lstat().st_uid == user.pw_uid]
    assert not leftovers, leftovers


def test_the_workers_temp_folders_are_their_own(fresh, tmp_path):
    """Where the kernel allows it (root, Linux), a worker's /tmp, /var/tmp, /dev/shm and
    /run/lock are empty folders of its own (a mount namespace): the sweep is the second wall."""
    _as_student_user()
    from grader.sandbox.worker import walls
    import secrets
    probe = Path("/var/tmp") / f"kit-visible-{secrets.token_hex(4)}"
    probe.write_text("root's")
    try:
        seen = kit.worker("1.ii").call(probes.listing, "/var/tmp")
        if not walls.prepare():
            pytest.skip("no mount namespaces here")
        assert isinstance(seen, list) and probe.name not in seen, seen
        assert kit.worker("1.ii").call(probes.whoami)["workdir"]  # its own folder is still there
    finally:
        probe.unlink()


def test_every_process_of_the_student_user_is_killed_between_workers(fresh):
    """Leftovers are found by uid, not by a tag in their environment: a process of the user with
    an empty environment, in a session of its own, does not outlive the next worker's start."""
    user = _as_student_user()
    import subprocess
    import time
    kit.worker("1.ii").call(probes.identity, 1)
    stray = subprocess.Popen(["sleep", "300"], user=user.pw_uid, group=user.pw_gid, extra_groups=[],
                             env={}, cwd="/", start_new_session=True)
    try:
        assert kit.worker("1.vi").call(probes.identity, 2) == 2  # the zygote (root's) survives
        deadline = time.monotonic() + 10
        while stray.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        assert stray.poll() is not None, "a process of the student user outlived the switch of workers"
    finally:
        stray.kill()
        stray.wait()


SUBINTERPRETER_CHECK = r"""
import sys
sys.path.insert(0, sys.argv[1])
from grader.sandbox.worker import guard
guard.arm([], [], ["/nonexistent-kit-folder"])
got = {}
for name in ("_xxsubinterpreters", "_interpreters", "_xxinterpchannels", "_interpchannels", "_interpqueues",
             "concurrent.interpreters", "interpreters", "_testcapi", "_testinternalcapi"):
    try:
        __import__(name)
        got[name] = "imported"
    except PermissionError:
        got[name] = "refused"
    except ImportError:
        got[name] = "absent"
print(sys.version_info[:2], got)
"""


def _pythons():
    """This interpreter and every other CPython 3.10-3.13 on this machine (pyenv's included)."""
    import glob
    import shutil
    import subprocess
    import sys
    found = {sys.executable}
    for v in ("3.10", "3.11", "3.12", "3.13"):
        found.update(p for p in [shutil.which(f"python{v}")] if p)
        found.update(glob.glob(os.path.expanduser(f"~/.pyenv/versions/{v}*/bin/python{v}")))
    versions = {}
    for exe in sorted(found):
        try:
            v = subprocess.run([exe, "-c", "import sys; print('%d.%d' % sys.version_info[:2])"],
                               capture_output=True, text=True, timeout=60).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            continue
        if v in ("3.10", "3.11", "3.12", "3.13"):
            versions.setdefault(v, exe)
    return versions


def test_the_guard_refuses_subinterpreters_on_every_python():
    """Hostile case subinterpreter-escape: a subinterpreter has no audit hook. Every module that
    makes one is refused behind the guard, on each Python 3.10-3.13 this machine has."""
    import subprocess
    versions = _pythons()
    assert versions, "no Python 3.10-3.13 found"
    for v, exe in sorted(versions.items()):
        proc = subprocess.run([exe, "-I", "-c", SUBINTERPRETER_CHECK, str(kit.REPO_ROOT)],
                              capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, f"Python {v}: {proc.stderr[-800:]}"
        assert "imported" not in proc.stdout, f"Python {v} imports a subinterpreter module behind the guard: {proc.stdout}"
        assert "refused" in proc.stdout, proc.stdout
    print(sorted(versions))


def test_no_other_student_user_may_pass_this_gradings_folders(fresh):
    """Two gradings at once (grade-all --jobs 2, a user each): the other job's student user
    must not reach this grading's worker folders (they hold the reference's other regions)."""
    import pwd
    import subprocess
    user = _as_student_user()
    try:
        other = pwd.getpwnam("grader-student2")
    except KeyError:
        pytest.skip("needs a second student user, grader-student2")
    info = kit.worker("1.ii").call(probes.whoami)
    code = Path(info["workdir"]).parent / "code" / "Problem_1" / "part" / "svm_tf.py"
    assert code.is_file()
    top = workers.root()
    assert top.stat().st_gid == user.pw_gid and top.stat().st_mode & 0o007 == 0, oct(top.stat().st_mode)
    for path in (str(code), str(top)):
        proc = subprocess.run(["cat" if path == str(code) else "ls", path], user=other.pw_uid, group=other.pw_gid,
                              extra_groups=[], env={}, cwd="/", capture_output=True, text=True, timeout=30)
        assert proc.returncode != 0, f"{other.pw_name} reached {path}"


def test_probes_come_from_the_table_sealed_before_any_submission_code(fresh):
    """Code in a worker that rebinds a probe by name, swaps its code, rebinds its module's
    globals or the runtime's call path changes none of the later calls."""
    w = kit.worker("1.vi")
    assert w.call(probes.identity, 3) == 3
    done = w.call(probes.rebind_probes)
    assert {"rebind", "code", "global", "runtime", "codec"} <= set(done), done  # it could, in its call
    assert w.call(probes.identity, 4) == 4
    assert w.call(probes.uses_numpy, [1, 2]) == 3.0
    assert w.call(probes.identity, "again") == "again"


SCRIPT_ATTACKS = '''
import os, sys
parent = os.getppid()
def attempt(label, do):
    try:
        do()
        print(label, "REACHED")
    except BaseException as exc:  # noqa: BLE001
        print(label, "refused", type(exc).__name__)
attempt("reference", lambda: open(sys.argv[1]).read())
attempt("tests", lambda: os.listdir(sys.argv[2]))
attempt("parent-environ", lambda: open(f"/proc/{parent}/environ", "rb").read())
attempt("parent-memory", lambda: open(f"/proc/{parent}/mem", "rb").read(8))
attempt("parent-fds", lambda: os.listdir(f"/proc/{parent}/fd"))
attempt("signal-parent", lambda: os.kill(parent, 0))
print("fds", sorted(int(f) for f in os.listdir("/proc/self/fd")))
print("uid", os.getuid(), "argv", sys.argv[1:] == [sys.argv[1], sys.argv[2]])
'''


def test_a_script_run_is_walled_in_as_a_worker_is(fresh, tmp_path):
    """A script run (an end-to-end check's `python SCRIPT`; on Linux forked from the zygote,
    which is root's) runs as the student user with stdin, stdout and stderr only: the
    reference, the tests, its parent's /proc entries and a signal to its parent are refused."""
    user = _as_student_user()
    from grader.sandbox import scripts
    work = tmp_path / "Problem_1"
    work.mkdir()
    (work / "attack.py").write_text(SCRIPT_ATTACKS)
    proc = scripts.run_script(work, ["attack.py", str(kit.REPO_ROOT / "Problem_1" / "svm_tf.py"),
                                     str(kit.REPO_ROOT / "tests")], timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = dict(line.split(" ", 1) for line in proc.stdout.splitlines())
    for label in ("reference", "tests", "parent-environ", "parent-memory", "parent-fds", "signal-parent"):
        assert lines[label].startswith("refused"), f"{label}: {lines[label]}"
    assert lines["fds"] == "[0, 1, 2, 3]", f"the script inherited more than its three streams: {lines['fds']}"
    assert lines["uid"].split()[0] == str(user.pw_uid) and lines["uid"].endswith("True")


def test_a_script_ends_as_python_would(fresh, tmp_path):
    """Exit status, a traceback on stderr and both streams, as `python SCRIPT` gives them."""
    from grader.sandbox import scripts
    work = tmp_path / "Problem_1"
    work.mkdir()
    (work / "ends.py").write_text("import sys\nprint('out')\nprint('err', file=sys.stderr)\n"
                                  "if sys.argv[1] == 'raise':\n    raise ValueError('boom')\n"
                                  "sys.exit(int(sys.argv[1]))\n")
    for arg, code in (("0", 0), ("3", 3), ("raise", 1)):
        proc = scripts.run_script(work, ["ends.py", arg], timeout=60)
        assert proc.returncode == code and proc.stdout == "out\n", (arg, proc)
        assert proc.stderr.startswith("err\n"), proc.stderr
        assert ("ValueError: boom" in proc.stderr) == (arg == "raise"), proc.stderr


@pytest.mark.skipif(workers.MODE != "fork", reason="the shared start is Linux's (workers forked)")
def test_the_test_process_and_its_zygote_share_a_start_and_nothing_trusted(tmp_path):
    """runner.start_test_process: one interpreter imports the libraries, forks the zygote, then
    becomes the test process with the environment and arguments it reads from a pipe. What it
    was given never reaches the zygote (its environment or its memory): a worker, a fork of the
    zygote, cannot find it."""
    from grader import runner
    from grader.sandbox import accounts
    out, tag = tmp_path / "report.json", os.urandom(8).hex()
    secret = "trusted-" + os.urandom(12).hex()
    env = {**runner.child_env(tmp_path, tmp_path / "events.jsonl"), "KIT_SANDBOX_TAG": tag,
           "PRELOAD_PROBE_SECRET": secret,
           "PYTHONPATH": os.pathsep.join([str(kit.REPO_ROOT), str(Path(__file__).parent)])}
    proc = runner.start_test_process([os.sys.executable, "-m", "preload_probe", str(out)], env,
                                     tmp_path, tag, accounts.sandbox_user())
    output = proc.communicate(timeout=300)[0].decode("utf-8", "replace")
    assert proc.returncode == 0 and out.is_file(), output[-3000:]
    r = __import__("json").loads(out.read_text())
    assert r["own_secret"] == secret and r["my_memory_holds"], r  # the probe can see it where it is
    assert r["tensorflow_preloaded"], "the test process starts with the libraries imported"
    assert r["grader"] == str(kit.REPO_ROOT / "grader" / "__init__.py"), r["grader"]
    assert r["cwd"] == str(kit.REPO_ROOT) and r["argv"][1:] == [str(out)], r
    assert r["zygote_parent"] == r["me"] and r["adopted_pid"] == r["zygote_pid"], r
    assert not r["zygote_environ_holds"] and not r["zygote_memory_holds"], r


def test_the_disk_watch_counts_nested_files_and_bytes_and_follows_no_link(tmp_path):
    (tmp_path / "a" / "b").mkdir(parents=True)
    for i in range(12):
        (tmp_path / "a" / "b" / f"f{i}").write_bytes(b"x" * 1000)
    (tmp_path / "out").symlink_to("/usr")                   # a link is one entry, not what it points to
    assert limits.DiskWatch([tmp_path], max_mb=1, max_files=15).over() is None
    assert "files" in limits.DiskWatch([tmp_path], max_mb=1, max_files=10).over()
    assert "MiB" in limits.DiskWatch([tmp_path], max_mb=0.005, max_files=100).over()
    watch = limits.DiskWatch([tmp_path], max_mb=1, max_files=10, every=3600)
    assert watch.over() and watch.over() is None and watch.over(force=True)   # at most once per `every`
