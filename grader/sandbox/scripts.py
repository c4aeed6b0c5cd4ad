"""Run a student's whole script (`python svm_tf.py --type hog`) in the sandbox: as the
unprivileged user where the grader is root, with the guard and the resource limits (the
end-to-end checks, and the tests of the given scripts)."""
from __future__ import annotations

import json
import os
import re
import secrets
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from grader import loading
from grader.pipes import CappedReader
from grader.sandbox import accounts, client, limits, processes, shield, userfiles

OUTPUT_LIMIT = 1 << 20  # bytes of a script's stdout / stderr kept


def script_env() -> dict:
    """The environment of a script run without the sandbox (a headless student machine)."""
    env = dict(os.environ)
    env.update(MPLBACKEND="Agg", TF_CPP_MIN_LOG_LEVEL="2", PYTHONUNBUFFERED="1",
               SDL_VIDEODRIVER="dummy")
    env.pop("DISPLAY", None)
    env.pop("WAYLAND_DISPLAY", None)
    return env


def _writable_roots(cwd: Path, args) -> list[Path]:
    """Where a script may write: its cwd and the make_problem_dir folders it runs in."""
    cwd = Path(cwd).resolve()
    paths = [cwd] + [(cwd / str(a)).resolve() for a in args if not str(a).startswith("-")]
    roots = {cwd}
    for d in loading.PROBLEM_DIRS:
        if any(p == d or p.is_relative_to(d) or d.is_relative_to(p) for p in paths):
            roots.add(d)
    return sorted(roots)


def _problem_of(cwd: Path, args) -> int:
    for p in [cwd, *cwd.parents]:
        if re.fullmatch(r"Problem_[123]", p.name):
            return int(p.name[8:])
    m = re.search(r"Problem_([123])", str(args[0])) if args else None
    return int(m.group(1)) if m else 0


def _timed_out(args, timeout, out: str):
    pytest.fail(f"`python {' '.join(map(str, args))}` did not finish in {timeout} s; "
                f"last output:\n{out[-3000:]}", pytrace=False)


def run_script(cwd: Path, args: list[str], timeout: float = 600) -> subprocess.CompletedProcess:
    """Run `python <args>` in cwd as a student would, in the sandbox. A hang fails the test
    with what it printed."""
    cwd = Path(cwd).resolve()
    if client.MODE == "inprocess":  # Windows: no sandbox, no limits (a student's own checks)
        try:
            return subprocess.run([sys.executable, *map(str, args)], cwd=cwd, env=script_env(),
                                  capture_output=True, text=True, timeout=timeout)
        except subprocess.TimeoutExpired as exc:
            out = exc.stdout.decode("utf-8", "replace") if isinstance(exc.stdout, bytes) else (exc.stdout or "")
            _timed_out(args, timeout, out)
    roots = _writable_roots(cwd, args)
    user = accounts.sandbox_user()
    # No worker is alive beside the script (a worker's code folder holds the reference's regions
    # of the other parts; the script runs all of the submission's).
    client.stop_workers()
    locked_here = user is not None and not accounts.has_user_lock(user)
    client.lock_user(user)
    home = client.root() / f"script-{secrets.token_hex(8)}"  # HOME, TMPDIR: not in the kit
    home.mkdir(mode=0o700)
    userfiles.own(home, user)
    opened = []  # folders made passable for the script: closed again after it
    if user is not None:
        # The script's folders become the worker user's; the way to them passable for this user
        # only (root's folders lent to its group, g+x), never for every user (o+x): another
        # grading's student user must not reach this kit copy.
        for root in roots:
            userfiles.own_tree(root, user)
            for parent in root.parents:
                info = parent.stat()
                if info.st_mode & 0o001 or (info.st_gid == user.pw_gid and info.st_mode & 0o010):
                    continue
                if info.st_uid != 0:
                    os.chmod(parent, info.st_mode | 0o001)  # not root's: as before
                else:
                    os.chown(parent, -1, user.pw_gid)
                    os.chmod(parent, (info.st_mode | 0o010) & 0o7777)
                opened.append((parent, info.st_mode & 0o7777, info.st_gid))
    rules = client.root() / f"script-policy-{secrets.token_hex(8)}.json"
    # The script and its arguments travel in this file, not on the command line (which every
    # user can read in /proc): the command line names only the rules file.
    rules.write_text(json.dumps({"problem": _problem_of(cwd, args), "deny_read": shield.deny_read(),
                                 "argv": [str(a) for a in args],
                                 "allow_read": shield.allow_read(),
                                 "allow_write": [str(r) for r in roots] + [str(home)]}))
    os.chmod(rules, 0o644)
    env = limits.env(home)
    env["PYTHONUNBUFFERED"] = "1"
    keep = shield.keep_paths(client.root(), *roots, cwd)
    cpu_s = timeout * (os.cpu_count() or 1) + 60
    if client.MODE == "fork":
        # Forked from the zygote, which imported TensorFlow once: a script run saves that import.
        zygote = processes.zygote()
        r_out, w_out = os.pipe()
        r_err, w_err = os.pipe()
        try:
            pid = zygote.fork(cwd, (w_out, w_err), cpu_s, op="script", env=env, keep=keep, rules=str(rules))
        finally:
            os.close(w_out)
            os.close(w_err)
        proc = processes.ForkedScript(zygote, pid)
        stdout_pipe, stderr_pipe = os.fdopen(r_out, "rb"), os.fdopen(r_err, "rb")
    else:
        proc = subprocess.Popen(client.runtime_command("--script", str(rules)), cwd=cwd, env=env,
                                stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                start_new_session=True, preexec_fn=limits.preexec(cpu_s, user, keep=keep))
        stdout_pipe, stderr_pipe = proc.stdout, proc.stderr
    out, err = CappedReader(stdout_pipe, OUTPUT_LIMIT), CappedReader(stderr_pipe, OUTPUT_LIMIT)
    clock = limits.Clock(proc.pid, timeout)  # CPU time, at most the wall time: load does not count
    disk, too_much = limits.DiskWatch([*roots, home]), None
    try:
        while proc.poll() is None and not clock.expired():
            too_much = disk.over()
            if too_much:
                break
            time.sleep(0.25)
        timed_out = proc.poll() is None and not too_much
    finally:
        try:
            os.killpg(proc.pid, 9)
        except (ProcessLookupError, PermissionError):
            pass
        if user is not None:  # every process of the user, then every file it left
            if client.holds_lock(user):
                accounts.kill_user(user.pw_uid)
        proc.wait()
        rules.unlink(missing_ok=True)
        shutil.rmtree(home, ignore_errors=True)
        if user is not None:
            # The kit copies (the reference, in the kit's own runs) are the grader's again, with
            # any link or hard link the script left removed: the test then reads the outputs and
            # writes there by path. Outermost folders first (each holds the ones inside it).
            for root in roots:
                if not any(other in root.parents for other in roots):
                    userfiles.reclaim_tree(root)
            for parent, mode, gid in reversed(opened):
                os.chown(parent, -1, gid)
                os.chmod(parent, mode)
            # Then every file the user left elsewhere (the script's outputs in its folders are
            # root's by now: the sweep takes only what the user owns).
            if client.holds_lock(user):
                userfiles.remove_user_files(user.pw_uid)
        if locked_here and not client.workers_alive():
            accounts.user_unlock(user)
    stdout, stderr = out.text(), err.text()
    if timed_out:
        _timed_out(args, timeout, stdout)
    if too_much:
        stderr += (f"\n[grader] the script wrote {too_much} into its folders (a script may keep at most "
                   f"{disk.limits_text()}) and was stopped\n")
    elif proc.returncode < 0:  # a signal: say what it most likely means, where the test shows stderr
        stderr += f"\n[grader] {limits.describe_exit(proc.returncode, 'the script')}\n"
    return subprocess.CompletedProcess(args, proc.returncode, stdout, stderr)
