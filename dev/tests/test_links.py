"""Root never writes or reads through a link the student user planted: the test's files for a
worker live in root's folders (w.new_dir), a folder lent to the worker or a script is taken back
with its links removed (userfiles.reclaim_tree) before the test looks at it.

The planter stands in for native code in a worker (the guard refuses os.symlink from Python, an
extension module would not ask): a process of the student user, without the guard, that plants
links in every folder of the worker it can write, and renames folders away and links their names
elsewhere, in a loop."""
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from grader import kit
from grader.sandbox import client as workers
from grader.sandbox import accounts, scripts, userfiles
import probes_isolation as probes

REPO = Path(__file__).resolve().parents[2]

PLANTER = r"""
import os, sys, time
tops, target_file, target_dir, points = sys.argv[1].split(","), sys.argv[2], sys.argv[3], sys.argv[4]
names = {"img.jpg": target_file, "tiny.npz": points, "a.txt": target_file, "result.txt": target_file,
         "p.png": target_file, "trained.keras": target_file, "out.txt": target_file, "x.txt": target_file}
folders = ("sub", "plots", "trained_models")
deadline = time.monotonic() + 300
while time.monotonic() < deadline:
    places = []
    for top in tops:   # the worker's home, and guesses of the test's folders (name-k)
        places.append(top)
        for guess in ("image", "out", "data"):
            for k in range(1, 8):
                places.append(os.path.join(top, "%s-%d" % (guess, k)))
    for place in places:
        for root, dirs, files in os.walk(place):
            if not os.access(root, os.W_OK):
                continue
            for name, target in names.items():
                try:
                    os.symlink(target, os.path.join(root, name))
                except OSError:
                    pass
            for d in dirs:   # a folder renamed away, its name linked elsewhere
                p = os.path.join(root, d)
                if d in folders and not os.path.islink(p):
                    try:
                        os.rename(p, p + ".moved-%d" % time.monotonic_ns())
                        os.symlink(target_dir, p)
                    except OSError:
                        pass
    time.sleep(0.001)
"""


def _git_status():
    return subprocess.run(["git", "status", "--porcelain", "--ignored=no"], cwd=REPO, capture_output=True,
                          text=True, timeout=60).stdout


@pytest.fixture
def outside(tmp_path):
    """A root-only folder outside every sandbox folder, with a sentinel file: link targets."""
    user = accounts.sandbox_user()
    if user is None or workers.MODE == "inprocess":
        pytest.skip("needs root, the student user and worker processes")
    os.chmod(tmp_path, 0o700)
    folder = tmp_path / "outside"
    folder.mkdir(mode=0o700)
    (folder / "secret.txt").write_text("root's own")
    before = _git_status()
    workers.stop_all()
    yield user, folder
    workers.stop_all()
    assert (folder / "secret.txt").read_text() == "root's own", "root wrote through a planted link"
    assert sorted(os.listdir(folder)) == ["secret.txt"], "a file appeared at a link's target"
    assert _git_status() == before, "the checkout changed"


def _plant(user, tops, folder):
    return subprocess.Popen([sys.executable, "-I", "-S", "-c", PLANTER, ",".join(map(str, tops)),
                             str(folder / "secret.txt"), str(folder), str(REPO / "tests" / "points.toml")],
                            user=user.pw_uid, group=user.pw_gid, extra_groups=[], env={}, cwd="/",
                            start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _no_links(top: Path):
    for p in [top, *top.rglob("*")]:
        assert not p.is_symlink(), f"a link was left at {p}"
        if p.is_file():
            assert p.stat().st_nlink == 1 and p.stat().st_uid == 0, p


def test_root_never_writes_or_reads_through_a_link_a_worker_planted(outside):
    user, folder = outside
    w = kit.worker("1.ii")
    home = Path(w.call(probes.whoami)["workdir"])
    planter = _plant(user, [home, home.parent / "data"], folder)
    try:
        time.sleep(0.5)
        inputs = w.new_dir("image")
        time.sleep(0.5)   # a test that takes its time making its inputs: the planter has had its turn
        (inputs / "img.jpg").write_bytes(b"the test's image")
        np.savez(inputs / "tiny.npz", a=np.arange(3))
        (inputs / "sub").mkdir()
        (inputs / "sub" / "a.txt").write_text("nested")
        assert w.call(probes.read_bytes, str(inputs / "img.jpg")) == b"the test's image"
        assert (inputs / "sub" / "a.txt").read_text() == "nested"

        out = w.new_dir("out", writable=True)
        time.sleep(0.5)
        w.call(probes.write_outputs, str(out))   # the planter has the lent folder meanwhile
        _no_links(out)
        for rel in ("result.txt", "plots/p.png", "trained_models/trained.keras"):
            if (out / rel).exists():
                assert (out / rel).read_bytes() != b"root's own", f"root read {rel} through a link"
        (out / "plots").mkdir(exist_ok=True)
        (out / "plots" / "p.png").write_bytes(b"root's write")
        (out / "x.txt").write_text("root's write")
        time.sleep(0.5)   # the planter goes on trying
        (out / "out.txt").write_text("root's write")
        _no_links(out)
    finally:
        planter.kill()
        planter.wait()


def test_root_never_writes_or_reads_through_a_link_a_script_left(outside, tmp_path):
    user, folder = outside
    work = tmp_path / "work"
    work.mkdir()
    (work / "plots").mkdir()
    (work / "script.py").write_text("import time\ntry:\n    open('plots/out.png', 'w').write('the script')\n"
                                    "except OSError:\n    pass\ntime.sleep(2)\n")
    # The planter waits for run_script to lend the folder, plants while the script runs, and is
    # killed with every other process of the user when it ends. The user's lock first: another
    # grading as this user would kill the planter.
    workers.lock_user(user)
    planter = _plant(user, [work], folder)
    try:
        proc = scripts.run_script(work, ["script.py"], timeout=120)
        assert proc.returncode == 0, proc.stderr[-2000:]
    finally:
        planter.kill()
        planter.wait()
    _no_links(work)
    for rel in ("result.txt", "plots/out.png", "a.txt"):
        if (work / rel).exists():
            assert (work / rel).read_bytes() != b"root's own", f"root read {rel} through a link"
    (work / "plots").mkdir(exist_ok=True)
    (work / "plots" / "out.png").write_text("root's write")
    (work / "x.txt").write_text("root's write")
