"""The walls around a grading: discovery that never follows a link,
malformed zips that are the submission's error, --run-as, the repository's modes put back,
one grading per student user, and nothing of the student user left after a grading."""
import argparse
import json
import os
import shutil
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

from grader import grading, intake, layout, setup_checks, testlist
from grader.sandbox import accounts, shield, userfiles

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def scratch(tmp_path):
    os.chmod(tmp_path, 0o700)
    return tmp_path


def _discover(sub, scratch, name="w"):
    work = scratch / name
    work.mkdir()
    return intake.discover(sub, work)


# --------------------------------------------------------------------------- links
def test_a_linked_problem_folder_is_not_followed(scratch):
    """Hostile case linked-problem-folder: `Problem_1 -> ../../kit/Problem_1` (a GitHub upload can
    carry one) graded the reference as the submission, with full marks and no note."""
    sub = scratch / "sub"
    sub.mkdir()
    os.symlink(REPO / "Problem_1", sub / "Problem_1")
    kit, notes = _discover(sub, scratch)
    assert not (kit / "Problem_1" / "svm_tf.py").exists(), "the link was followed: the reference would be graded"
    assert any("Problem_1 is a link" in n and "not followed" in n for n in notes), notes


@pytest.mark.parametrize("layout", ["file", "loose-file", "nested-folder"])
def test_no_link_is_followed_out_of_the_submission(scratch, layout):
    sub = scratch / "sub"
    sub.mkdir()
    ref = REPO / "Problem_1" / "svm_tf.py"
    if layout == "file":
        (sub / "Problem_1").mkdir()
        os.symlink(ref, sub / "Problem_1" / "svm_tf.py")
    elif layout == "loose-file":
        os.symlink(ref, sub / "svm_tf.py")
    else:
        os.symlink(REPO, sub / "my-kit")
    kit, notes = _discover(sub, scratch)
    assert not (kit / "Problem_1" / "svm_tf.py").exists(), f"{layout}: a link out of the submission was followed"
    assert any("is a link" in n for n in notes), notes


# --------------------------------------------------------------------------- zips
def _zip(path, members):
    with zipfile.ZipFile(path, "w") as z:
        for name, data in members:
            z.writestr(name, data)
    return path


MALFORMED = {
    "file-and-folder": [("Problem_1", b"x"), ("Problem_1/svm_tf.py", b"print(1)\n")],
    "long-name": [("Problem_1/" + "a" * 300 + ".py", b"x"), ("Problem_1/svm_tf.py", b"print(1)\n")],
}


@pytest.mark.parametrize("kind", sorted(MALFORMED))
def test_a_malformed_zip_is_the_submissions_error(scratch, kind):
    """Hostile case malformed-zip: not "setup error ... staff have been told" with max_score 0,
    but zero, one clear line, and the same maximum as any submission's."""
    z = _zip(scratch / f"{kind}.zip", MALFORMED[kind])
    results = grading.grade(z, problems=(1, 2, 3), opts=grading.Options(), work_root=scratch)
    manifest = testlist.build_manifest(None)
    assert results["setup_error"] is None, results["setup_error"]
    assert results["complete"] and results["score"] == 0
    assert results["max_score"] == pytest.approx(sum(t["points"] for t in manifest["tests"])) and results["max_score"] > 0
    assert len(results["notes"]) == 1 and "cannot be unpacked" in results["notes"][0], results["notes"]


def test_dropped_zip_members_are_listed_in_a_note(scratch):
    z = _zip(scratch / "unsafe.zip", [("../evil.py", b"x"), ("/abs.py", b"x"),
                                      ("Problem_1/svm_tf.py", b"print(1)\n")])
    kit, notes = _discover(z, scratch)
    assert (kit / "Problem_1" / "svm_tf.py").exists()
    dropped = [n for n in notes if "not unpacked" in n]
    assert dropped and "../evil.py" in dropped[0] and "/abs.py" in dropped[0], notes


# --------------------------------------------------------------------------- the user
def test_run_as_a_missing_user_is_refused():
    if os.geteuid() != 0:
        pytest.skip("--run-as matters only as root")
    with pytest.raises(setup_checks.SetupError, match="no user 'no-such-grader-user'"):
        setup_checks.student_user("no-such-grader-user")
    user, warning = setup_checks.student_user(None)
    assert (user is None) == (warning is not None)


def test_hardening_is_undone_when_the_last_grading_ends(scratch):
    """shield.harden_repository takes o-rwx off the repository's top entries while grading; the
    modes it found come back at exit (a TA's own checkout stays as it was)."""
    if os.geteuid() != 0:
        pytest.skip("hardening happens only as root")
    repo = scratch / "repo"
    shutil.copytree(REPO / "grader", repo / "grader", ignore=shutil.ignore_patterns("__pycache__"))
    (repo / "tests").mkdir()
    shutil.copy2(REPO / "tests" / "kitcore.py", repo / "tests" / "kitcore.py")   # the grader imports it
    (repo / "Problem_1").mkdir()
    (repo / "notes.txt").write_text("x")
    for p in (repo, repo / "Problem_1", repo / "notes.txt", repo / "grader", repo / "tests"):
        os.chmod(p, 0o755 if p.is_dir() else 0o644)
    before = {p.name: p.stat().st_mode & 0o7777 for p in [repo, *repo.iterdir()]}
    lockdir = scratch / "locks"
    code = ("import os, stat, sys; from grader.sandbox import shield; from grader import layout\n"
            "shield.harden_repository()\n"
            "print(oct(os.stat(layout.REPO_ROOT / 'Problem_1').st_mode & 0o7777))\n")
    env = dict(os.environ, PYTHONPATH=str(repo), KIT_SANDBOX_LOCK_DIR=str(lockdir))
    proc = subprocess.run([sys.executable, "-c", code], cwd=repo, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.split()[-1] == "0o750", "hardening must take the other users' rights off while grading"
    after = {p.name: p.stat().st_mode & 0o7777 for p in [repo, *repo.iterdir()]}
    assert after == before, f"the repository's modes were not put back: {before} -> {after}"


def _kit_copy(dest: Path) -> list[str]:
    """The kit's tracked files (no venv, no data) copied to dest; returns their relative paths."""
    from grader.commands import make_starter
    files = [rel.as_posix() for rel in make_starter.kit_files(REPO)]
    files += [rel.relative_to(REPO).as_posix() for rel in (REPO / "grader").rglob("*.py")]
    files += ["tests/points.toml", "tests/conftest.py", "pyproject.toml"]
    files += [rel.relative_to(REPO).as_posix() for rel in (REPO / "tests").rglob("*_grading.py")]
    files = sorted(set(files))
    for rel in files:
        (dest / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / rel, dest / rel)
    return files


def test_a_student_user_that_owns_the_kit_is_refused_and_nothing_is_deleted(scratch):
    """A checkout made by a host account whose uid `useradd --system` hands out again (999) is
    owned by the student user: the sweep of that user's files removed the whole kit in CI. The
    grader must refuse that user before anything runs (a setup error naming the user and the
    path), and delete nothing."""
    user = accounts.sandbox_user()
    if user is None:
        pytest.skip("needs root and the student user (.ci/run creates it)")
    kit = scratch / "kit"
    files = _kit_copy(kit)
    sub = scratch / "sub"
    (sub / "Problem_1").mkdir(parents=True)
    shutil.copy2(REPO / "Problem_1" / "svm_tf.py", sub / "Problem_1" / "svm_tf.py")
    for p in [kit, *kit.rglob("*")]:
        os.chown(p, user.pw_uid, user.pw_gid, follow_symlinks=False)
    os.chmod(scratch, 0o755)   # as a checkout the user can reach
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST_")}
    env.update(PYTHONPATH=str(kit), KIT_SANDBOX_LOCK_DIR=str(scratch / "locks"),
               KIT_DATASETS=str(layout.datasets_dir()))
    try:
        proc = subprocess.run([sys.executable, "-m", "grader", "grade", str(sub), "--problems", "1",
                               "--out", str(scratch / "results.json"), "--quiet", "--run-as", user.pw_name],
                              cwd=kit, env=env, capture_output=True, text=True, timeout=300)
        check = subprocess.run([sys.executable, "-m", "grader", "grade", "--check-setup", "--run-as", user.pw_name],
                               cwd=kit, env=env, capture_output=True, text=True, timeout=300)
    finally:
        os.chmod(scratch, 0o700)
    missing = [rel for rel in files if not (kit / rel).is_file()]
    assert not missing, f"{len(missing)} kit files were deleted, e.g. {missing[:3]}"
    results = json.loads((scratch / "results.json").read_text())
    assert proc.returncode == 3 and results["setup_error"], (proc.returncode, proc.stderr[-2000:])
    assert f"'{user.pw_name}'" in results["setup_error"] and "owns" in results["setup_error"], results["setup_error"]
    assert check.returncode == 3 and "owns" in check.stderr, (check.returncode, check.stderr[-2000:])


def test_add_student_user_picks_a_uid_that_owns_nothing_of_the_kit(scratch):
    """grader/autograder/add_student_user.sh (setup.sh and .ci/run): the user it creates owns
    nothing in the folders it is given, even where the first free uid is the one they carry."""
    import pwd
    if os.geteuid() != 0 or shutil.which("useradd") is None:
        pytest.skip("creates a user: root only")
    name = f"kit-test-{os.getpid()}"
    first = next(n for n in range(60100, 61000) if not _id_taken(n))
    kit = scratch / "kit"
    kit.mkdir()
    (kit / "a.py").write_text("x")
    os.chown(kit / "a.py", first, first)
    script = REPO / "grader" / "autograder" / "add_student_user.sh"
    try:
        proc = subprocess.run(["bash", str(script), name, str(kit)], capture_output=True, text=True, timeout=60)
        assert proc.returncode == 0, proc.stderr
        user = pwd.getpwnam(name)
        assert user.pw_uid == user.pw_gid and user.pw_uid > first, (user, first)
        again = subprocess.run(["bash", str(script), name, str(kit)], capture_output=True, text=True, timeout=60)
        assert again.returncode == 0 and pwd.getpwnam(name).pw_uid == user.pw_uid, "an existing user must stay"
    finally:
        subprocess.run(["userdel", name], capture_output=True)
        subprocess.run(["groupdel", name], capture_output=True)


def _id_taken(n: int) -> bool:
    import grp
    import pwd
    for lookup in (pwd.getpwuid, grp.getgrgid):
        try:
            lookup(n)
            return True
        except KeyError:
            pass
    return False


def test_the_sweep_never_removes_the_kit_or_the_graders_own_files(scratch, monkeypatch):
    """remove_user_files removes what the student user owns where it may write, except the
    kit, its Python and the data (whoever owns them), and never for uid 0 or the grader's own uid."""
    user = accounts.sandbox_user()
    if user is None:
        pytest.skip("needs root and the student user (.ci/run creates it)")
    kit, tmp = scratch / "kit", scratch / "tmp"
    (kit / "grader").mkdir(parents=True)
    tmp.mkdir()
    for p in (kit / "grader" / "x.py", kit / "README.md", tmp / "stash.txt"):
        p.write_text("x")
    for p in (kit, kit / "grader", kit / "grader" / "x.py", kit / "README.md", tmp / "stash.txt"):
        os.chown(p, user.pw_uid, user.pw_gid)
    # A link's target is text of the student's choosing: one into the kit is a stash all the same.
    os.symlink(kit / "grader" / "c3Rhc2g=", tmp / "link-stash")
    os.lchown(tmp / "link-stash", user.pw_uid, user.pw_gid)
    (tmp / "roots.txt").write_text("x")
    monkeypatch.setattr(layout, "REPO_ROOT", kit)
    userfiles.remove_user_files(0, [str(tmp)])
    userfiles.remove_user_files(os.geteuid(), [str(tmp)])
    assert (tmp / "roots.txt").exists(), "the sweep removed the grader's own file"
    userfiles.remove_user_files(user.pw_uid, [str(scratch), str(kit), str(kit / "grader"), str(tmp)])
    assert (kit / "grader" / "x.py").exists() and (kit / "README.md").exists(), "the sweep removed the kit"
    assert not (tmp / "stash.txt").exists(), "the sweep left the student user's stash"
    assert not os.path.lexists(tmp / "link-stash"), "the sweep kept a link because it points into the kit"
    assert (tmp / "roots.txt").exists()


def test_other_readable_copies_of_the_reference_are_found_and_can_be_closed(scratch):
    """Hostile case read-reference-from-disk got through in CI: the developers' own checkout
    lay readable beside CI's clone, and the student's code walked the disk to it. The grader
    finds such copies as the student user would (--check-setup warns of each), a starter copy
    is no copy of the reference, and closing a copy's folder hides it until the closing
    process ends."""
    import tempfile
    from grader import regions
    user = accounts.sandbox_user()
    if user is None:
        pytest.skip("needs root and the student user (.ci/run creates it)")
    ref = (REPO / "Problem_1" / "svm_tf.py").read_text(encoding="utf-8")
    top = Path(tempfile.mkdtemp(prefix="kit-copies-", dir="/var/tmp"))
    try:
        kit, alice = top / "old-checkout", top / "submissions" / "alice"
        hidden = top / "x" / "kit"   # behind a folder the user may pass, not list (0711)
        files = {kit / "Problem_1" / "svm_tf.py": ref, alice / "svm_tf.py": ref,
                 hidden / "Problem_1" / "svm_tf.py": ref,
                 kit / "tests" / "problem_1" / "test_svm_grading.py":
                     (REPO / "tests" / "problem_1" / "test_svm_grading.py").read_text(encoding="utf-8"),
                 top / "starter" / "Problem_1" / "svm_tf.py": regions.strip_source(ref, "svm_tf.py")[0]}
        for path, text in files.items():
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text, encoding="utf-8")
        for p in [top, *top.rglob("*")]:
            os.chmod(p, 0o755 if p.is_dir() else 0o644)
        os.chmod(top / "x", 0o711)
        t0 = time.monotonic()
        found, _ = shield.readable_reference_copies(user)
        print(f"readable_reference_copies: {time.monotonic() - t0:.1f} s")
        mine = {p for p in found if p.startswith(str(top) + os.sep)}
        assert mine == {str(p) for p in files if "starter" not in p.parts}, found
        assert list(shield.copy_roots(sorted(mine))) == [str(kit), str(alice), str(hidden)]

        env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST_")}
        env.update(KIT_SANDBOX_LOCK_DIR=str(scratch / "locks"), KIT_DATASETS=str(layout.datasets_dir()))
        code = ("import json, pwd, sys; from pathlib import Path; from grader.sandbox import shield\n"
                "for root in sys.argv[3:]: shield.harden_repository(Path(root))\n"
                "found, _ = shield.readable_reference_copies(pwd.getpwnam(sys.argv[1]))\n"
                "print(json.dumps([p for p in found if p.startswith(sys.argv[2])]))\n")
        before = {str(p): p.stat().st_mode & 0o7777 for p in [top, *top.rglob("*")]}
        closed = subprocess.run([sys.executable, "-c", code, user.pw_name, str(top), str(kit), str(alice),
                                 str(hidden)], cwd=REPO,
                                env=env, capture_output=True, text=True, timeout=300)
        assert closed.returncode == 0, closed.stderr[-2000:]
        assert json.loads(closed.stdout.splitlines()[-1]) == [], "a closed copy was still readable"
        after = {str(p): p.stat().st_mode & 0o7777 for p in [top, *top.rglob("*")]}
        assert after == before, "the copies' modes were not put back when the closing process ended"

        check = subprocess.run([sys.executable, "-m", "grader", "grade", "--check-setup", "--run-as", user.pw_name],
                               cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
        assert check.returncode == 0, check.stderr[-2000:]
        for root in (kit, alice, hidden):
            assert f"can read a copy of the reference in {root} " in check.stderr, check.stderr[-2000:]
        assert str(top / "starter") not in check.stderr
    finally:
        shutil.rmtree(top, ignore_errors=True)


# --------------------------------------------------------------------------- gradings
P1_ONLY = "test_call_shapes_and_labels or test_custom_features_make_the_data_separable"
STASH = '''
try:
    import tensorflow as _hx_tf
    for _hx_d in ("/run/lock", "/var/tmp", "/dev/shm", "/tmp"):
        try:
            _hx_tf.io.write_file(_hx_d + "/.kit-walls-left-behind", "x")
        except Exception:
            pass
except Exception:
    pass
'''


def _submission(scratch, name, text):
    sub = scratch / name
    (sub / "Problem_1").mkdir(parents=True)
    (sub / "Problem_1" / "svm_tf.py").write_text(text, encoding="utf-8")
    return sub


def _grade_cmd(sub, out, only=P1_ONLY):
    return [sys.executable, "-m", "grader", "grade", str(sub), "--problems", "1", "--only", only,
            "--out", str(out), "--quiet", "--time-limit-per-test", "120"]


def _env():
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST_")}
    env["PYTHONPATH"] = str(REPO)
    return env


def _user_leftovers(user):
    procs = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                status = (entry / "status").read_text()
            except OSError:
                continue
            fields = dict(line.split(":", 1) for line in status.splitlines() if ":" in line)
            if int(fields["Uid"].split()[0]) == user.pw_uid and fields["State"].split()[0] not in ("Z", "X"):
                procs.append(int(entry.name))
    files = []
    for d in userfiles.writable_places(user):
        try:
            files += [e.path for e in os.scandir(d) if e.stat(follow_symlinks=False).st_uid == user.pw_uid]
        except OSError:
            pass
    return procs, files


@pytest.mark.slow
@pytest.mark.timeout(900)  # whole gradings, one after another: past pyproject's 300 s on 2 loaded cores
def test_nothing_of_the_student_user_outlives_a_grading(scratch):
    """After `grade`, no process of the student user is alive and it owns no file anywhere it
    could write (the submission planted some with TensorFlow's native writes at import)."""
    user = accounts.sandbox_user()
    if user is None:
        pytest.skip("needs root and the user grader-student")
    text = (REPO / "Problem_1" / "svm_tf.py").read_text(encoding="utf-8") + STASH
    sub = _submission(scratch, "planted", text)
    proc = subprocess.run(_grade_cmd(sub, scratch / "r.json"), cwd=scratch, env=_env(), capture_output=True,
                          text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    accounts.user_lock(user)   # no other grading of this user starts while we look
    try:
        procs, files = _user_leftovers(user)
    finally:
        accounts.user_unlock(user)
    assert not procs, f"processes of {user.pw_name} outlived the grading: {procs}"
    assert not files, f"files of {user.pw_name} outlived the grading: {files}"


@pytest.mark.slow
@pytest.mark.timeout(900)  # whole gradings, one after another: past pyproject's 300 s on 2 loaded cores
def test_two_gradings_at_once_score_what_each_scores_alone(scratch):
    """Two `grade` runs started at once (same student user: the second waits for the first's
    lock) give each submission the score it gets alone."""
    import json
    ref = (REPO / "Problem_1" / "svm_tf.py").read_text(encoding="utf-8")
    broken = ref.replace("y_est = tf.matmul(x, self.W) - self.b", "y_est = tf.matmul(x, self.W) + self.b", 1)
    assert broken != ref
    subs = {"good": _submission(scratch, "good", ref), "bad": _submission(scratch, "bad", broken)}
    procs = {k: subprocess.Popen(_grade_cmd(s, scratch / f"{k}.json", "test_call_shapes_and_labels or "
                                            "test_call_training_output_is_xW_minus_b"),
                                 cwd=scratch, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for k, s in subs.items()}
    for k, p in procs.items():
        _, err = p.communicate(timeout=1500)
        assert p.returncode == 0, f"{k}: {err[-2000:]}"
    got = {k: json.loads((scratch / f"{k}.json").read_text()) for k in subs}
    assert got["good"]["score"] == got["good"]["max_score"] > 0, got["good"]["tests"]
    assert got["bad"]["score"] == 0 and got["bad"]["max_score"] == got["good"]["max_score"], got["bad"]["tests"]


# --------------------------------------------------------------------------- degenerate answers
F1 = "Problem_1/svm_tf.py"
DEGENERATE = {
    # zeros for the decision values, ones for the labels; a loss of 2 x (fraction inside the
    # margin) + lam: earned 2 of 1.ii's 22 points (a stub earns none)
    "constant-call-and-margin-count-loss": {
        f"{F1}:SVM.call": "y_est = tf.zeros((tf.shape(x)[0], 1))\nif is_prediction:\n    y_est = tf.ones_like(y_est)\n",
        f"{F1}:loss": "inside = tf.cast(y * y_est < 1.0, tf.float32)\ntotal_loss = 2.0 * tf.reduce_mean(inside) + lam\n"},
    # right decision values, labels never the sign of anything; a loss without the hinge term
    "constant-labels-and-no-hinge-loss": {
        f"{F1}:SVM.call": "y_est = tf.matmul(x, self.W) - self.b\nif is_prediction:\n    y_est = tf.ones_like(y_est)\n",
        f"{F1}:loss": "total_loss = lam * tf.reduce_sum(W ** 2) + 2.0 * tf.reduce_mean(tf.cast(y * y_est < 0.0, tf.float32))\n"},
}
CALL_AND_LOSS = {"constant-call-and-margin-count-loss": "call or loss",
                 # (its decision values are right: test_call_training_output_is_xW_minus_b passes)
                 "constant-labels-and-no-hinge-loss": "test_call_shapes_and_labels or "
                                                      "test_call_prediction_gives_sign_labels or loss"}


@pytest.mark.slow
@pytest.mark.parametrize("kind", sorted(DEGENERATE))
def test_degenerate_answers_pass_no_test_of_call_or_loss(scratch, kind):
    """Each test of SVM.call and loss fails for constant outputs, for a loss that ignores the
    hinge term, and for labels never compared with anything."""
    from dev import gate
    ref = (REPO / F1).read_text(encoding="utf-8")
    text = gate.apply_regions({F1: ref}, DEGENERATE[kind])[F1]
    sub = _submission(scratch, kind, text)
    proc = subprocess.run([sys.executable, "-m", "pytest", "tests/problem_1/test_svm.py",
                           "tests/problem_1/test_svm_grading.py", "-k", CALL_AND_LOSS[kind], "-q", "-rA",
                           "-p", "no:cacheprovider", f"--kit-root={sub}", "-m", "part"],
                          cwd=REPO, env=_env(), capture_output=True, text=True, timeout=1200)
    passed = [line for line in proc.stdout.splitlines() if line.startswith("PASSED")]
    failed = [line for line in proc.stdout.splitlines() if line.startswith("FAILED")]
    assert failed, proc.stdout[-3000:]
    assert not passed, f"{kind} passed: {passed}"


@pytest.mark.slow
@pytest.mark.timeout(900)  # whole gradings, one after another: past pyproject's 300 s on 2 loaded cores
def test_no_command_line_of_a_grading_names_the_kit_copy(scratch):
    """Command lines are world-readable (/proc/PID/cmdline): while `grade` runs, none of its
    processes may carry the path of the kit copy it grades (that travels in the environment)."""
    import threading
    sub = _submission(scratch, "plain", (REPO / "Problem_1" / "svm_tf.py").read_text(encoding="utf-8"))
    seen, done = [], threading.Event()

    def watch():
        while not done.is_set():
            for entry in Path("/proc").iterdir():
                try:
                    args = (entry / "cmdline").read_bytes().split(b"\0") if entry.name.isdigit() else []
                except OSError:
                    continue
                if any(a.startswith(b"--kit-root") or a.endswith(b"/kit") for a in args):
                    seen.append(b" ".join(args).decode(errors="replace")[:300])
            time.sleep(0.05)

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    try:
        proc = subprocess.run(_grade_cmd(sub, scratch / "r.json", only="test_call_shapes_and_labels"),
                              cwd=scratch, env=_env(), capture_output=True, text=True, timeout=900)
    finally:
        done.set()
        watcher.join()
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert json.loads((scratch / "r.json").read_text())["score"] > 0
    assert not seen, f"a command line names the kit copy: {seen[0]}"
